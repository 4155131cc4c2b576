"""Selector parameters of the daemon's queries (``?max_age=0.5;history=5;bundle``).

Each helper returns the parameter's value or raises
:class:`~frisch.service.errors.DaemonError` ``bad_parameter`` with what was
wrong, so a typo is an error reply, never a silent default.
"""

from __future__ import annotations

import math
from typing import Any

from .errors import DaemonError


def param(params: Any, name: str) -> Any:
    """A query parameter's raw value, or None when it is absent or empty."""
    try:
        value = params.get(name)
    except Exception:
        return None
    return None if value in (None, "") else value


def float_param(params: Any, name: str, default: float, limit: float) -> float:
    """A number of seconds in ``[0, limit]``; DaemonError ``bad_parameter`` otherwise.

    >>> float_param({"max_age": "2.5"}, "max_age", 0.0, 60.0)
    2.5
    >>> float_param({}, "max_age", 0.0, 60.0)
    0.0
    """
    value = param(params, name)
    if value is None:
        return default
    try:
        x = float(value)
    except ValueError:
        x = math.nan
    if not 0.0 <= x <= limit:
        raise DaemonError("bad_parameter",
                          f"{name} must be a number of seconds in [0, {limit:g}], got {value!r}")
    return x


def int_param(params: Any, name: str, default: int) -> int:
    """A non-negative integer; ``bad_parameter`` otherwise (``-1``, ``1.5``, ``abc``).

    >>> int_param({"history": "5"}, "history", 0), int_param({}, "history", 0)
    (5, 0)
    """
    value = param(params, name)
    if value is None:
        return default
    text = str(value).strip()
    if not (text.isascii() and text.isdigit()):
        raise DaemonError("bad_parameter",
                          f"{name} must be a non-negative integer, got {value!r}")
    return int(text)


def items(params: Any) -> dict[str, str]:
    """Selector parameters as a plain dict (zenoh ``Parameters`` or a mapping)."""
    try:
        return dict(params.items()) if hasattr(params, "items") else dict(params)
    except Exception:
        return {}


def flag_param(params: Any, name: str) -> bool:
    """A flag: absent is False; present bare (``?bundle``), ``1`` or ``true`` is True.

    >>> flag_param({"bundle": ""}, "bundle"), flag_param({}, "bundle")
    (True, False)
    >>> flag_param({"bundle": "false"}, "bundle")
    False
    """
    try:
        value = params.get(name)
    except Exception:
        return False
    if value is None:
        return False
    text = str(value).strip().lower()
    if text in ("", "1", "true", "yes"):
        return True
    if text in ("0", "false", "no"):
        return False
    raise DaemonError("bad_parameter", f"{name} is a flag (bare, true or false), got {value!r}")
