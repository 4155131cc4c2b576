"""Kind ``frisch``: the Frisch solution set of the accumulated sample covariance.

References
----------
[BBRF] Massaroli et al., "A Novel Recursive Linear Estimator Based on the
       Frisch Scheme" (``papers/bbrf-bounding-box-recursive-frisch.txt``).
[GDS]  Guidorzi, Diversi, Soverini, "Some Issues on Errors-in-Variables
       Identification", Part I.
[RFS]  Linden et al., gradient-based recursive Frisch scheme
       (``papers/rfs-gradient-recursive-frisch.txt``), eq. 24-26 (forgetting).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .._base import Config, Estimator
from .._errors import RowsError
from .._validate import check_bool, check_float, check_int
from ._common import MAX_ABS, _check_normalize, _describe, _field
from ._moments import _moments_update
from ._paper import bbrf_paper_rows
from ._single_set import frisch_set


@dataclasses.dataclass
class FrischConfig(Config):
    """Config of kind ``frisch``."""

    n: int = dataclasses.field(metadata={"doc": "number of variables (row width), >= 2"})
    forgetting: float = _field(1.0, "exponential forgetting factor lambda in (0, 1] "
                                    "(RFS eq. 24-26); 1 = plain average of all rows")
    normalize: int | None = _field(None, "index of the coefficient fixed to 1 "
                                         "(default n-1, the last)")
    demean: bool = _field(False, "false: covariance X^T X / N about zero (the papers); "
                                 "true: about the running (weighted) mean")

    def validate(self) -> None:
        self.n = check_int("n", self.n, lo=2, hi=1000)
        self.forgetting = check_float("forgetting", self.forgetting, lo=0.0, hi=1.0,
                                      lo_open=True)
        self.normalize = _check_normalize(self.normalize, self.n)
        self.demean = check_bool("demean", self.demean)


class Frisch(Estimator):
    """Frisch solution set (simplex of the n OLS solutions) of the sample covariance.

    Accumulates ``Sigma = sum beta_i x_i x_i^T / sum beta_i`` over every row
    (optional exponential forgetting, [RFS eq. 24-26]) and serves the total
    simplex [BBRF eq. 6, 10; GDS Theorem 3], its bounding box and volumes
    [BBRF eq. 8, 15] and Kalman's Maxcor = 1 test [GDS Theorem 2].
    """

    kind = "frisch"
    max_abs = MAX_ABS
    ConfigClass = FrischConfig
    row_recursive = True
    columns = "x1..xn (n variables of the relation a1 x1 + ... + an xn = 0)"
    invalid_configs = [
        ({"n": 1}, "n"),
        ({"n": "3"}, "n"),
        ({"forgetting": 0.0}, "forgetting"),
        ({"forgetting": 1.5}, "forgetting"),
        ({"normalize": 3}, "normalize"),
        ({"normalize": 1.5}, "normalize"),
        ({"demean": "yes"}, "demean"),
    ]
    config: FrischConfig

    @property
    def width(self) -> int:
        return self.config.n

    def _init_state(self) -> None:
        n = self.config.n
        self._weight = 0.0
        self._mean = np.zeros(n)
        self._scatter = np.zeros((n, n))

    def _update(self, x: np.ndarray) -> None:
        w, mean, scat = _moments_update(self._weight, self._mean, self._scatter, x,
                                        self.config.forgetting, self.config.demean)
        if not (math.isfinite(w) and np.isfinite(mean).all() and np.isfinite(scat).all()):
            raise RowsError("rows overflow the covariance", code="degenerate")
        self._weight, self._mean, self._scatter = w, mean, scat

    def covariance(self) -> np.ndarray | None:
        """Current (weighted) sample covariance, or None before the first row."""
        if self._weight <= 0.0:
            return None
        return self._scatter / self._weight

    def _estimate(self) -> dict[str, Any]:
        cfg = self.config
        n, k = cfg.n, cfg.normalize
        out: dict[str, Any] = {
            "n": n,
            "normalize": k,
            "coefficients": [i for i in range(n) if i != k],      # free_indices(n, k)
            "effective_samples": float(self._weight),
            "lower": None, "upper": None, "center": None,
            "box_volume": None, "simplex_volume": None, "vertices": None,
            "maxcor_one": False, "maxcor_margin": None, "max_noise_variances": None,
        }
        flags: list[str] = []
        cov = self.covariance()
        if cov is None:
            out.update(ready=False, reason="no samples yet")
            return out
        need = n + int(cfg.demean)
        fs = frisch_set(cov, k) if self.samples >= need else None
        if fs is None or not fs.ok:
            out.update(ready=False, reason="covariance is not positive definite "
                                           f"(need >= {need} linearly independent rows)")
            return out
        out.update(_describe(fs))
        if not fs.maxcor_one:
            flags.append("maxcor_not_one")
        if not fs.bounded:
            flags.append("unbounded_simplex")
            out.update(ready=False, reason=f"an OLS solution has coefficient {k} equal to 0: "
                                           "the simplex is unbounded", flags=flags)
            return out
        lower, upper = fs.lower.tolist(), fs.upper.tolist()
        out.update(
            ready=True,
            lower=lower,
            upper=upper,
            center=[0.5 * (lo + hi) for lo, hi in zip(lower, upper, strict=True)],
            box_volume=fs.box_volume,
        )
        if flags:
            out["flags"] = flags
        return out

    def _get_state(self) -> dict[str, Any]:
        return {"weight": float(self._weight), "mean": self._mean.copy(),
                "scatter": self._scatter.copy()}

    def _set_state(self, data: dict[str, Any]) -> None:
        n = self.config.n
        self._weight = float(data["weight"])
        self._mean = np.array(data["mean"], dtype=np.float64).reshape(n)
        self._scatter = np.array(data["scatter"], dtype=np.float64).reshape(n, n)

    @classmethod
    def example_config(cls) -> dict[str, Any]:
        return {"n": 3}

    @classmethod
    def simulate(cls, config: dict[str, Any], n_rows: int, rng: np.random.Generator) -> np.ndarray:
        """The BBRF paper's model with real noise delta = 0.3 (:func:`bbrf_paper_rows`)."""
        return bbrf_paper_rows(n_rows, rng, delta=0.3, noise=True, n=int(config["n"]))
