"""Config and shared bookkeeping of the coloured-output-noise kinds.

:class:`ColouredConfig` (orders ``na``, ``nb``, instrument length ``l >= na + 1``
of eq. 24 and 27, forgetting factor of eq. 45, identifiability ratio) and
:class:`_ColouredBase`, which keeps the weighted covariance of ``z_i``
(eq. 44-45) for ``frisch-coloured`` (``_frisch``) and
``rfs-coloured`` (``_rfs``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .._base import Config, Estimator
from .._errors import ConfigError
from .._validate import check_float, check_int
from ._example import coloured_rows
from ._moments import Layout


# ------------------------------------------------------------------ configs
@dataclasses.dataclass
class ColouredConfig(Config):
    """Common config of both coloured-noise kinds."""

    na: int = dataclasses.field(default=1, metadata={"doc": "order of A(q^-1) (>= 1)"})
    nb: int = dataclasses.field(default=1, metadata={"doc": "order of B(q^-1) (>= 1)"})
    l: int | None = dataclasses.field(  # noqa: E741 - the paper's name
        default=None,
        metadata={"doc": "instrument length (eq. 24), >= na + 1; default na + 1"})
    forgetting: float = dataclasses.field(
        default=1.0, metadata={"doc": "forgetting factor lambda in (0, 1] (eq. 45)"})
    identifiability_ratio: float = dataclasses.field(
        default=0.25,
        metadata={"doc": "identifiable iff se(sigma_u) <= ratio * sigma_u_max"})

    def validate(self) -> None:
        self.na = check_int("na", self.na, lo=1, hi=20)
        self.nb = check_int("nb", self.nb, lo=1, hi=20)
        if self.l is None:
            self.l = self.na + 1
        self.l = check_int("l", self.l, lo=1, hi=60)
        if self.l < self.na + 1:
            raise ConfigError("l", f"must be >= na + 1 = {self.na + 1} (eq. 27), got {self.l}")
        self.forgetting = check_float("forgetting", self.forgetting, lo=0.0, hi=1.0,
                                      lo_open=True)
        self.identifiability_ratio = check_float("identifiability_ratio",
                                                 self.identifiability_ratio, lo=0.0,
                                                 lo_open=True)


_INVALID = [
    ({"na": 0}, "na"),
    ({"na": 1.5}, "na"),
    ({"nb": 0}, "nb"),
    ({"nb": "2"}, "nb"),
    ({"l": 1}, "l"),
    ({"forgetting": 0.0}, "forgetting"),
    ({"forgetting": 1.5}, "forgetting"),
    ({"identifiability_ratio": 0.0}, "identifiability_ratio"),
]



class _ColouredBase(Estimator):
    """Shared bookkeeping: the weighted covariance of ``z_i`` (eq. 44-45)."""

    ConfigClass = ColouredConfig
    columns = "u, y"
    invalid_configs = _INVALID

    @property
    def width(self) -> int:
        return 2

    @property
    def lay(self) -> Layout:
        return self._lay

    def _init_state(self) -> None:
        cfg = self.config
        self._lay = Layout(cfg.na, cfg.nb, cfg.l)
        self._jbar = self._lay.jbar()
        n = self._lay.n
        self.S = np.zeros((n, n))
        self.W = 0.0
        self.W2 = 0.0
        self.count = 0
        self.hist = np.zeros((0, 2))

    @property
    def min_regressors(self) -> int:
        return 2 * self._lay.n

    def _new_hist(self, x: np.ndarray) -> np.ndarray:
        data = np.vstack([self.hist, x])
        return data[data.shape[0] - min(self._lay.history, data.shape[0]):].copy()

    def _base_state(self) -> dict[str, Any]:
        return {"S": self.S.copy(), "W": float(self.W), "W2": float(self.W2),
                "count": int(self.count), "hist": self.hist.copy()}

    def _set_base_state(self, data: dict[str, Any]) -> None:
        n = self._lay.n
        self.S = np.array(data["S"], dtype=np.float64).reshape(n, n)
        self.W = float(data["W"])
        self.W2 = float(data["W2"])
        self.count = int(data["count"])
        self.hist = np.array(data["hist"], dtype=np.float64).reshape(-1, 2)

    @property
    def n_eff(self) -> float:
        return self.W * self.W / self.W2 if self.W2 > 0 else 0.0

    def _not_ready(self, reason: str, **extra: Any) -> dict[str, Any]:
        out = {"ready": False, "reason": reason, "identifiable": False,
               "identifiability_reason": reason, "theta": None, "sigma_u": None,
               "rho_y": None, "regressors": int(self.count)}
        out.update(extra)
        return out

    @classmethod
    def example_config(cls) -> dict[str, Any]:
        return {"na": 1, "nb": 1, "l": 2}

    @classmethod
    def simulate(cls, config: dict[str, Any], n_rows: int,
                 rng: np.random.Generator) -> np.ndarray:
        cfg = ColouredConfig.from_dict(config)
        return coloured_rows(n_rows, rng, white_input=False, na=cfg.na, nb=cfg.nb)
