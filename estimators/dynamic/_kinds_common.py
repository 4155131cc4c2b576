"""Parts shared by the dynamic kinds of ``_kinds_frisch`` and ``_recursive``.

Config checks of the orders (RFS paper eq. 2a-2b, A3: ``nb <= na``), of the
forgetting factor (eq. 24-26) and of the number of instruments (eq. 21); the
invalid configs every dynamic kind rejects; the not-ready estimate and the
``sigma_u`` value (one float, or one per input in the MISO case); and
``_ArxExample``, the example config and data of every dynamic kind (RFS paper
eq. 51, simulated by ``_system``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from .._base import Config
from .._validate import check_float, check_int
from ._system import arx_rows, default_system

#: the smallest forgetting factor lambda a config may give
MIN_FORGETTING = 1e-3


# ----------------------------------------------------------------------------- configs
def _check_orders(cfg: Any, inputs: bool = True) -> None:
    cfg.na = check_int("na", cfg.na, lo=1, hi=64)
    cfg.nb = check_int("nb", cfg.nb, lo=1, hi=cfg.na)   # A3: nb <= na
    if inputs:
        cfg.n_inputs = check_int("n_inputs", cfg.n_inputs, lo=1, hi=16)
    # below MIN_FORGETTING, eq. 36c's P *= W / lw overflows within a few rows
    cfg.forgetting = check_float("forgetting", cfg.forgetting, lo=MIN_FORGETTING, hi=1.0)


def _check_zeta(cfg: Any) -> None:
    low = cfg.na + cfg.nb + 1
    if cfg.n_zeta is None:
        cfg.n_zeta = low
    cfg.n_zeta = check_int("n_zeta", cfg.n_zeta, lo=low, hi=1024)


_ORDER_ERRORS: list[tuple[dict[str, Any], str]] = [
    ({"na": 0}, "na"),
    ({"na": 1.5}, "na"),
    ({"nb": 0}, "nb"),
    ({"na": 2, "nb": 3}, "nb"),
    ({"forgetting": 0.0}, "forgetting"),
    ({"forgetting": 1.01}, "forgetting"),
    ({"forgetting": "x"}, "forgetting"),
    ({"n_inputs": 0}, "n_inputs"),
]


# ------------------------------------------------------------------------ shared parts
def _not_ready(reason: str, flags: list[str] | None = None,
               keys: tuple[str, ...] = ("theta", "sigma_y", "sigma_u"), **extra: Any
               ) -> dict[str, Any]:
    out: dict[str, Any] = {"ready": False, "reason": reason}
    out.update(dict.fromkeys(keys))
    out.update(extra)
    if flags:
        out["flags"] = flags
    return out


def _u_value(v: np.ndarray, m: int) -> Any:
    arr = np.asarray(v, dtype=np.float64).reshape(-1)
    return float(arr[0]) if m == 1 else arr.tolist()


class _ArxExample:
    """The example config and data shared by the dynamic kinds: RFS paper eq. 51
    (MISO: :func:`default_system` with one B and one noise variance per input)."""

    ConfigClass: ClassVar[type[Config]]

    @classmethod
    def example_config(cls) -> dict[str, Any]:
        return {"na": 2, "nb": 2}

    @classmethod
    def simulate(cls, config: dict[str, Any], n_rows: int, rng: np.random.Generator
                 ) -> np.ndarray:
        cfg = cls.ConfigClass.from_dict(config)
        sys_ = default_system(cfg.na, cfg.nb, getattr(cfg, "n_inputs", 1))
        return arx_rows(n_rows, rng, **sys_)
