"""The offline dynamic Frisch kinds ``frisch-dynamic`` and ``rafs``, with their configs.

``frisch-dynamic`` is the offline dynamic Frisch scheme (white noise, SISO and
MISO) on the session's covariances, solved on request (RFS paper eq. 16-23,
25-26, 50; Guidorzi, Diversi and Soverini, Part II eq. 13-37 and
"Multivariable Frisch identification"); ``rafs`` the repeatedly applied Frisch
scheme (RFS paper section 4.1): the same solution every ``solve_every``
samples. Both keep the window moments of eq. 25-26
(``_moments``) and solve with ``_frisch``.

:mod:`frisch.estimators.dynamic` names and registers the kinds.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np

from .._base import Config, Estimator
from .._errors import ConfigError
from .._validate import check_choice, check_int
from ._blocks import Blocks, extract_blocks, window_lags
from ._frisch import CRITERIA, FrischProblem
from ._kinds_common import (
    _ORDER_ERRORS,
    _ArxExample,
    _check_orders,
    _check_zeta,
    _not_ready,
    _u_value,
)
from ._linalg import Singular
from ._moments import Layout, WindowMoments


def solve_blocks(blocks: Blocks, na: int, nb: int, m: int, criterion: str,
                 curve_points: int = 0) -> dict[str, Any]:
    """Full offline solution, or ``{"singular": reason}`` when nothing is identifiable."""
    try:
        prob = FrischProblem(blocks, na, nb, m)
        sol = prob.solve(criterion)
        if curve_points:
            sol["curve"] = prob.curve(curve_points, sol["params"])
    except (Singular, np.linalg.LinAlgError) as exc:
        return {"singular": str(exc) or "singular covariance"}
    sol["sigma_u_max"] = prob.sigma_u_max
    sol["sigma_y_max"] = prob.sigma_y_max
    return sol


# ----------------------------------------------------------------------------- configs
@dataclasses.dataclass
class FrischDynamicConfig(Config):
    na: int = dataclasses.field(metadata={"doc": "order of A(q^-1) (eq. 2a)"})
    nb: int = dataclasses.field(metadata={"doc": "order of B(q^-1), nb <= na (eq. 2b, A3)"})
    n_inputs: int = dataclasses.field(default=1, metadata={"doc": "number of inputs m (MISO)"})
    n_zeta: int | None = dataclasses.field(
        default=None, metadata={"doc": "instruments per input (eq. 21), >= na+nb+1; "
                                       "default na+nb+1"})
    forgetting: float = dataclasses.field(
        default=1.0, metadata={"doc": "forgetting factor lambda, 0 < lambda <= 1 (eq. 24-26)"})
    criterion: str = dataclasses.field(
        default="yule-walker",
        metadata={"doc": "yule-walker (RFS eq. 19-23), covariance-matching (Part II eq. "
                         "20-29) or shifted-relation (Part II eq. 13-19)"})
    cm_lags: int | None = dataclasses.field(
        default=None, metadata={"doc": "covariance-matching: residual autocorrelation lags "
                                       "1..K compared (eq. 25-26); default na+nb"})
    curve_points: int = dataclasses.field(
        default=0, metadata={"doc": "if > 0, serve that many points of the admissible "
                                    "curve S(Sigma) (Part II Theorem 1)"})

    def validate(self) -> None:
        _check_orders(self)
        _check_zeta(self)
        self.criterion = check_choice("criterion", self.criterion, CRITERIA)
        if self.cm_lags is None:
            self.cm_lags = self.na + self.nb
        self.cm_lags = check_int("cm_lags", self.cm_lags, lo=1, hi=256)
        self.curve_points = check_int("curve_points", self.curve_points, lo=0, hi=1000)
        if self.curve_points == 1:
            raise ConfigError("curve_points", "must be 0 (off) or >= 2")


@dataclasses.dataclass
class RafsConfig(FrischDynamicConfig):
    solve_every: int = dataclasses.field(
        default=1, metadata={"doc": "solve the Frisch scheme every k-th sample (1 = every "
                                    "sample, as in RFS paper section 4.1)"})

    def validate(self) -> None:
        super().validate()
        self.solve_every = check_int("solve_every", self.solve_every, lo=1)


_FRISCH_ERRORS = _ORDER_ERRORS + [
    ({"n_zeta": 4}, "n_zeta"),
    ({"criterion": "maxcor"}, "criterion"),
    ({"cm_lags": 0}, "cm_lags"),
    ({"curve_points": 1}, "curve_points"),
    ({"curve_points": -2}, "curve_points"),
]


# ------------------------------------------------------------------------ shared parts
class _FrischBase(_ArxExample, Estimator):
    """Common machinery of ``frisch-dynamic`` and ``rafs``."""

    columns = "u, y (one row per time step; MISO: u1..um, y)"

    @property
    def width(self) -> int:
        return self.config.n_inputs + 1

    def _init_state(self) -> None:
        c = self.config
        self.lags = window_lags(c.na, c.nb, c.n_zeta, c.criterion, c.cm_lags)
        self.layout = Layout(c.na, c.nb, c.n_inputs, self.lags)
        self.moments = WindowMoments(self.layout, c.forgetting)
        n = c.na + 1 + c.n_inputs * c.nb
        biggest = n + 1 + c.n_inputs if c.criterion == "shifted-relation" else n
        self.min_windows = biggest + 1
        self.min_rows = self.lags + self.min_windows

    def _solve_now(self, moments: WindowMoments) -> dict[str, Any]:
        """Solve on the current moments; a plain record (arrays and scalars)."""
        c = self.config
        if moments.count < self.min_windows:
            return {"short": True}
        sw, weight = moments.current()
        blocks = extract_blocks(sw, self.layout, c.criterion, c.n_zeta, c.cm_lags)
        sol = solve_blocks(blocks, c.na, c.nb, c.n_inputs, c.criterion, c.curve_points)
        sol["regressors"] = int(moments.count)
        sol["weight"] = float(weight)
        return sol

    def _format(self, sol: dict[str, Any] | None, samples: int) -> dict[str, Any]:
        c = self.config
        m = c.n_inputs
        base = {"criterion": c.criterion}
        if sol is None or "short" in sol:
            return _not_ready(f"needs at least {self.min_rows} rows for na={c.na}, nb={c.nb}"
                              f" ({c.criterion}); has {samples}", **base)
        if "singular" in sol:
            return _not_ready(f"covariance singular: {sol['singular']} (constant or not "
                              "persistently exciting input?)", ["singular_covariance"], **base)
        out: dict[str, Any] = {
            "ready": True,
            "theta": np.asarray(sol["theta"]).tolist(),
            "sigma_y": float(sol["sigma_y"]),
            "sigma_u": _u_value(sol["sigma_u"], m),
            "sigma_u_max": _u_value(sol["sigma_u_max"], m),
            "sigma_y_max": float(sol["sigma_y_max"]),
            "cost": float(sol["cost"]),
            "regressors": int(sol["regressors"]),
            "weight": float(sol["weight"]),
            **base,
        }
        if "curve" in sol:
            cur = sol["curve"]
            out["curve"] = {"sigma_u": np.asarray(cur["sigma_u"]).tolist(),
                            "sigma_y": np.asarray(cur["sigma_y"]).tolist()}
        flags = list(sol.get("flags", []))
        if flags:
            out["flags"] = flags
        return out


def _record_state(sol: dict[str, Any] | None) -> dict[str, Any] | None:
    """A solution record as state: arrays copied, everything else plain."""
    if sol is None:
        return None
    out: dict[str, Any] = {}
    for k, v in sol.items():
        if isinstance(v, np.ndarray):
            out[k] = v.copy()
        elif isinstance(v, dict):
            out[k] = {kk: (vv.copy() if isinstance(vv, np.ndarray) else vv)
                      for kk, vv in v.items()}
        elif isinstance(v, list):
            out[k] = list(v)
        else:
            out[k] = v
    return out


class FrischDynamic(_FrischBase):
    """Offline dynamic Frisch scheme (white noise) on the session's covariances, on request.

    RFS paper eq. 16-23, 25-26, 50; Part II eq. 13-37 and MISO. The solution is
    cached per sample count, so repeated ``estimate()`` calls do not re-solve.
    """

    kind = "frisch-dynamic"
    preload = ("scipy.optimize",)
    ConfigClass = FrischDynamicConfig
    row_recursive = True    # the moments are split-invariant bit for bit; solved on request
    invalid_configs = _FRISCH_ERRORS

    def _init_state(self) -> None:
        super()._init_state()
        self._cache: tuple[int, dict[str, Any]] | None = None

    def _update(self, x: np.ndarray) -> None:
        self.moments.update(x)
        self._cache = None

    def _estimate(self) -> dict[str, Any]:
        if self._cache is not None and self._cache[0] == self.samples:
            return copy.deepcopy(self._cache[1])
        sol = self._solve_now(self.moments) if self.moments.count else None
        out = self._format(sol, self.samples)
        self._cache = (self.samples, copy.deepcopy(out))
        return out

    def solution(self) -> dict[str, Any] | None:
        """The raw solution record (numpy arrays) for scripts and tests."""
        return self._solve_now(self.moments) if self.moments.count else None

    def _get_state(self) -> dict[str, Any]:
        return {"moments": self.moments.get_state()}

    def _set_state(self, data: dict[str, Any]) -> None:
        self.moments.set_state(data["moments"])
        self._cache = None


class Rafs(_FrischBase):
    """Repeatedly applied Frisch scheme (RFS paper section 4.1): offline solution every k-th step.

    Covariances by eq. 25-26; at every sample count that is a multiple of
    ``solve_every`` the offline scheme (eq. 23) is solved; the estimate is the
    latest such solution (``solved_at``). Batches only solve at their last solve
    point: the intermediate solutions are overwritten unseen, and the result is
    the same as feeding the rows one at a time.
    """

    kind = "rafs"
    preload = ("scipy.optimize",)
    ConfigClass = RafsConfig
    row_recursive = True
    invalid_configs = _FRISCH_ERRORS + [({"solve_every": 0}, "solve_every")]

    def _init_state(self) -> None:
        super()._init_state()
        self.sol: dict[str, Any] | None = None
        self.solved_at = 0

    def _update(self, x: np.ndarray) -> None:
        k = self.config.solve_every
        start = self.samples
        end = start + x.shape[0]
        last = (end // k) * k          # last solve point in (start, end]
        moments = self.moments
        # WindowMoments.update replaces (never mutates) its arrays: references suffice
        saved = (moments.mean, moments.weight, moments.done, moments.tail)
        try:
            sol, solved_at = self.sol, self.solved_at
            if last > start:
                moments.update(x[:last - start])
                sol = self._solve_now(moments)
                solved_at = last
                if last < end:
                    moments.update(x[last - start:])
            else:
                moments.update(x)
        except BaseException:
            moments.mean, moments.weight, moments.done, moments.tail = saved
            raise
        self.sol, self.solved_at = sol, solved_at

    def _estimate(self) -> dict[str, Any]:
        out = self._format(self.sol, self.solved_at)
        out["solved_at"] = int(self.solved_at)
        if not out["ready"] and self.sol is None and self.samples:
            out["reason"] += f"; next solve at sample {self._next_solve()}"
        return out

    def _next_solve(self) -> int:
        k = self.config.solve_every
        return max(((self.samples // k) + 1) * k, -(-self.min_rows // k) * k)

    def _get_state(self) -> dict[str, Any]:
        return {"moments": self.moments.get_state(), "sol": _record_state(self.sol),
                "solved_at": int(self.solved_at)}

    def _set_state(self, data: dict[str, Any]) -> None:
        self.moments.set_state(data["moments"])
        self.sol = _record_state(data["sol"])
        self.solved_at = int(data["solved_at"])
