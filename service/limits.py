"""Limit checks on session configs and estimator state (see README, "Limits").

Every limit is an error code, never an out-of-memory: a config is checked
before the estimator is built, so no config can make it allocate without bound.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from .config import Limits
from .errors import DaemonError

ORDER_KEYS = ("na", "nb", "n_zeta", "l", "n_inputs", "order", "q")
WIDTH_KEYS = ("n",)
WINDOW_KEYS = ("m", "window")


def check_config(config: Any, lim: Limits) -> None:
    """Raise :class:`DaemonError` (``limit_exceeded``, ``invalid_config``) when a config
    would exceed a limit.

    >>> check_config({"n": 3, "m": 20}, Limits())
    >>> try:
    ...     check_config({"n": 3, "m": 2_000_000}, Limits())
    ... except DaemonError as exc:
    ...     print(exc.code, exc.message)
    limit_exceeded m=2000000 exceeds max_window=1000000
    """
    if not isinstance(config, dict):
        raise DaemonError("invalid_config", "config must be a map")
    for keys, cap, what in ((ORDER_KEYS, lim.max_order, "max_order"),
                            (WIDTH_KEYS, lim.max_width, "max_width"),
                            (WINDOW_KEYS, lim.max_window, "max_window")):
        for k in keys:
            v = config.get(k)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and v > cap:
                raise DaemonError("limit_exceeded", f"{k}={v} exceeds {what}={cap}")
    # any other size-like number (a kind this check does not know) is bounded too
    for path, v in _numbers(config):
        if abs(v) > lim.max_config_int:
            raise DaemonError("limit_exceeded",
                             f"{path}={v} exceeds max_config_int={lim.max_config_int}")
    m, n = config.get("m"), config.get("n")
    if (isinstance(m, int) and isinstance(n, int) and not isinstance(m, bool)
            and not isinstance(n, bool) and m * n > lim.max_window_cells):
        raise DaemonError("limit_exceeded", f"window m*n={m * n} exceeds "
                                           f"max_window_cells={lim.max_window_cells}")


def _numbers(obj: Any, path: str = "config", depth: int = 0) -> Iterator[tuple[str, int]]:
    """Every Python int inside a config (nested maps and lists), with its path."""
    if depth > 8:
        raise DaemonError("invalid_config", f"{path}: nested deeper than 8 levels")
    if isinstance(obj, bool):
        return
    if isinstance(obj, int):
        yield path, obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _numbers(v, f"{path}.{k}", depth + 1)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _numbers(v, f"{path}[{i}]", depth + 1)
