"""Dynamic EIV estimators, white noise: ``rls``, ``frisch-dynamic``, ``rafs``, ``rfs``.

Papers: Linden, Vinsonneau and Burnham, "Gradient-based approaches for
recursive Frisch scheme identification" (the RFS paper, all of it including
Appendix A) and Guidorzi, Diversi and Soverini, "Some issues on
errors-in-variables identification", Part II.

System (RFS paper eq. 1-3): ``A(q^-1) y0 = B(q^-1) u0`` with ``A = 1 + a1 q^-1 +
... + a_na q^-na`` and ``B = b1 q^-1 + ... + b_nb q^-nb`` (``nb <= na``, A3),
measured ``u = u0 + u~``, ``y = y0 + y~`` with white, mutually uncorrelated
noises of variances ``sigma_u``, ``sigma_y`` (A5-A6). Rows are ``[u, y]`` (one
per time step); with ``n_inputs = m > 1`` (Part II, "Multivariable Frisch
identification", MISO) rows are ``[u1 .. um, y]``, ``B`` is one polynomial of
degree ``nb`` per input and every input has its own noise variance.

Every estimate carries ``theta = [a1 .. a_na, b1 .. b_nb]`` (MISO: the ``b`` of
input 1, then input 2, ...).

Kinds
-----
``rls``             normalised-gain RLS, eq. 36 with the forgetting of eq. 24-26
                    (the biased baseline), :mod:`estimators.dyn_rls`.
``frisch-dynamic``  offline dynamic Frisch scheme on the session's covariances
                    (eq. 25-26), solved on request, :mod:`estimators.dyn_frisch`.
``rafs``            the repeatedly applied Frisch scheme (section 4.1): the same
                    solution every ``solve_every`` samples.
``rfs``             the gradient-based recursive Frisch scheme (sections 4.2-4.4,
                    Appendix A), :mod:`estimators.dyn_rfs`.

``arx_rows`` simulates the paper's example (eq. 51) or any other such system.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from scipy.signal import lfilter

from .base import Config, Estimator, check_choice, check_float, check_int
from .dyn_frisch import CRITERIA, extract_blocks, solve_blocks, window_lags
from .dyn_moments import Layout, WindowMoments
from .dyn_rfs import RFSCore
from .dyn_rls import RLSCore
from .errors import ConfigError
from .registry import register

# --------------------------------------------------------------------------- simulation
PAPER_A = (-1.5, 0.7)          # RFS paper eq. 51
PAPER_B = (1.0, 0.5)
PAPER_SIGMA_Y = 4.0
PAPER_SIGMA_U = 1.0


def arx_rows(n_rows: int, rng: np.random.Generator, *,
             a: Sequence[float] = PAPER_A,
             b: Sequence[float] | Sequence[Sequence[float]] = PAPER_B,
             sigma_u: float | Sequence[float] = PAPER_SIGMA_U,
             sigma_y: float = PAPER_SIGMA_Y,
             u_std: float = 1.0, burn_in: int = 200) -> np.ndarray:
    """Rows ``[u1 .. um, y]`` of the EIV system of RFS paper eq. 1-3 (default: eq. 51).

    The noise-free inputs are white Gaussian of standard deviation ``u_std``
    (the paper: unit variance); ``b`` is one coefficient list (SISO) or one list
    per input; ``sigma_u`` one variance or one per input. The first ``burn_in``
    samples are simulated and dropped so the output is stationary.
    """
    b_list = [list(map(float, b))] if np.ndim(b) == 1 else [list(map(float, x)) for x in b]
    m = len(b_list)
    su = np.broadcast_to(np.asarray(sigma_u, dtype=np.float64), (m,))
    total = int(n_rows) + int(burn_in)
    den = np.r_[1.0, np.asarray(a, dtype=np.float64)]
    u0 = u_std * rng.standard_normal((total, m))
    y0 = np.zeros(total)
    for i, bi in enumerate(b_list):
        y0 += lfilter(np.r_[0.0, bi], den, u0[:, i])
    u = u0 + np.sqrt(su)[None, :] * rng.standard_normal((total, m))
    y = y0 + np.sqrt(sigma_y) * rng.standard_normal(total)
    return np.column_stack([u, y])[burn_in:]


def default_system(na: int, nb: int, m: int) -> dict[str, Any]:
    """The system ``simulate`` uses for given orders (eq. 51 when na = nb = 2, m = 1).

    Other orders: ``A`` with distinct real poles evenly spaced from 0.8 down to
    -0.7 (0.8 alone when na = 1), input ``i`` with ``b = (-0.6)^i`` times
    ``[1, 0.5, -0.3, 0.2, -0.1, 0.05, 0.3, -0.2, 0.1, 0.1][:nb]`` rotated by ``i``,
    noise variances 0.1 on every signal, unit-variance white inputs.
    """
    if (na, nb, m) == (2, 2, 1):
        return {"a": PAPER_A, "b": PAPER_B, "sigma_u": PAPER_SIGMA_U, "sigma_y": PAPER_SIGMA_Y}
    poles = np.linspace(0.8, -0.7, na) if na > 1 else np.array([0.8])
    a = tuple(np.poly(poles)[1:].tolist())
    base = [1.0, 0.5, -0.3, 0.2, -0.1, 0.05, 0.3, -0.2, 0.1, 0.1]
    b = [tuple(((-0.6) ** i * np.roll(np.resize(base, nb), i)).tolist()) for i in range(m)]
    return {"a": a, "b": b[0] if m == 1 else b, "sigma_u": 0.1, "sigma_y": 0.1}


# ----------------------------------------------------------------------------- configs
def _check_orders(cfg: Any, inputs: bool = True) -> None:
    cfg.na = check_int("na", cfg.na, lo=1, hi=64)
    cfg.nb = check_int("nb", cfg.nb, lo=1, hi=cfg.na)   # A3: nb <= na
    if inputs:
        cfg.n_inputs = check_int("n_inputs", cfg.n_inputs, lo=1, hi=16)
    cfg.forgetting = check_float("forgetting", cfg.forgetting, lo=0.0, hi=1.0, lo_open=True)


def _check_zeta(cfg: Any) -> None:
    low = cfg.na + cfg.nb + 1
    if cfg.n_zeta is None:
        cfg.n_zeta = low
    cfg.n_zeta = check_int("n_zeta", cfg.n_zeta, lo=low, hi=1024)


@dataclasses.dataclass
class RLSConfig(Config):
    na: int = dataclasses.field(metadata={"doc": "order of A(q^-1) (eq. 2a)"})
    nb: int = dataclasses.field(metadata={"doc": "order of B(q^-1), nb <= na (eq. 2b, A3)"})
    n_inputs: int = dataclasses.field(default=1, metadata={"doc": "number of inputs m (MISO)"})
    forgetting: float = dataclasses.field(
        default=1.0, metadata={"doc": "forgetting factor lambda, 0 < lambda <= 1 (eq. 24-26)"})
    p0: float = dataclasses.field(
        default=1e4, metadata={"doc": "initial P = (p0/s^2) I, s^2 the mean square of the "
                                      "first regressor, with one prior sample of weight: a "
                                      "relative ridge of 1/p0"})

    def validate(self) -> None:
        _check_orders(self)
        self.p0 = check_float("p0", self.p0, lo=0.0, lo_open=True)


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


_FRISCH_ERRORS = _ORDER_ERRORS + [
    ({"n_zeta": 4}, "n_zeta"),
    ({"criterion": "maxcor"}, "criterion"),
    ({"cm_lags": 0}, "cm_lags"),
    ({"curve_points": 1}, "curve_points"),
    ({"curve_points": -2}, "curve_points"),
]


@register
class FrischDynamic(_FrischBase):
    """Offline dynamic Frisch scheme (white noise) on the session's covariances, on request.

    RFS paper eq. 16-23, 25-26, 50; Part II eq. 13-37 and MISO. The solution is
    cached per sample count, so repeated ``estimate()`` calls do not re-solve.
    """

    kind = "frisch-dynamic"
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


@register
class Rafs(_FrischBase):
    """Repeatedly applied Frisch scheme (RFS paper section 4.1): offline solution every k-th step.

    Covariances by eq. 25-26; at every sample count that is a multiple of
    ``solve_every`` the offline scheme (eq. 23) is solved; the estimate is the
    latest such solution (``solved_at``). Batches only solve at their last solve
    point: the intermediate solutions are overwritten unseen, and the result is
    the same as feeding the rows one at a time.
    """

    kind = "rafs"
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


@register
class RLS(_ArxExample, Estimator):
    """Normalised-gain recursive least squares (RFS paper eq. 36, forgetting eq. 24-26).

    The biased baseline: with noisy inputs and outputs ``theta`` converges to the
    LS limit of eq. 32, not to the true parameters. Serves ``theta`` and the
    nominal parameter covariance ``s^2 (sum beta phi phi^T)^-1``.
    """

    kind = "rls"
    ConfigClass = RLSConfig
    row_recursive = True
    columns = "u, y (one row per time step; MISO: u1..um, y)"
    invalid_configs = _ORDER_ERRORS + [({"p0": 0.0}, "p0"), ({"p0": -1.0}, "p0")]

    @property
    def width(self) -> int:
        return self.config.n_inputs + 1

    def _init_state(self) -> None:
        c = self.config
        self.layout = Layout(c.na, c.nb, c.n_inputs, c.na)
        self.idx, self.sign = self.layout.phibar()
        self.core = RLSCore(c.na + c.n_inputs * c.nb, c.forgetting, c.p0)
        self.hist = np.zeros((0, self.width))

    def _update(self, x: np.ndarray) -> None:
        raw = np.concatenate([self.hist, x]) if self.hist.size else x
        wins = self.layout.windows(raw)
        if wins.shape[0]:                    # RLSCore.run commits only at its end
            phibar = wins[:, self.idx] * self.sign
            self.core.run(np.ascontiguousarray(phibar[:, 1:]), wins[:, 0].copy())
        self.hist = np.array(raw[-self.layout.L:])

    def _estimate(self) -> dict[str, Any]:
        c = self.config
        p = self.core.p
        need = c.na + p + 1
        if self.core.count < p + 1:
            return _not_ready(f"needs at least {need} rows for na={c.na}, nb={c.nb}"
                              f" (one more regressor than parameters); has {self.samples}",
                              keys=("theta",), regressors=int(self.core.count))
        s = self.core.summary()
        out: dict[str, Any] = {
            "ready": True,
            "theta": s["theta"].tolist(),
            "residual_variance": s["residual_variance"],
            "covariance": s["covariance"].tolist() if "covariance" in s else None,
            "theta_std": s["theta_std"].tolist() if "theta_std" in s else None,
            "regressors": int(self.core.count),
            "weight": float(self.core.Wd),
        }
        if not s["well_conditioned"]:
            out["ready"] = False
            out["reason"] = ("regressor covariance singular (constant or not persistently "
                             "exciting input?): theta is the prior's ridge solution")
            out["flags"] = ["singular_covariance"]
        return out

    def _get_state(self) -> dict[str, Any]:
        return {"core": self.core.get_state(), "hist": self.hist.copy()}

    def _set_state(self, data: dict[str, Any]) -> None:
        self.core.set_state(data["core"])
        self.hist = np.array(data["hist"], dtype=np.float64).reshape(-1, self.width)


@dataclasses.dataclass
class RfsConfig(Config):
    na: int = dataclasses.field(metadata={"doc": "order of A(q^-1) (eq. 2a)"})
    nb: int = dataclasses.field(metadata={"doc": "order of B(q^-1), nb <= na (eq. 2b, A3)"})
    n_zeta: int | None = dataclasses.field(
        default=None, metadata={"doc": "instruments (eq. 21), >= na+nb+1; default na+nb+1"})
    forgetting: float = dataclasses.field(
        default=1.0, metadata={"doc": "forgetting factor lambda, 0 < lambda <= 1 (eq. 24-26)"})
    mu_u: float = dataclasses.field(
        default=0.05, metadata={"doc": "step size mu^u of the sigma_u gradient step (eq. 43); "
                                       "with step_rule=normalised a fraction of the "
                                       "Gauss-Newton step, with constant the paper's mu^u"})
    step_rule: str = dataclasses.field(
        default="normalised", metadata={"doc": "normalised: mu_k = mu_u / J'' (Gauss-Newton "
                                               "curvature, scale free); constant: mu_k = mu_u "
                                               "(the paper's choice, problem dependent)"})
    sigma_u0: float | None = dataclasses.field(
        default=None, metadata={"doc": "initial sigma_u; default: the offline Yule-Walker "
                                       "Frisch solution at initialisation"})
    n_init: int | None = dataclasses.field(
        default=None, metadata={"doc": "regressors accumulated before the recursion starts "
                                       "(Appendix A steps 2-4); default max(4(na+nb+1), 20)"})
    p0: float = dataclasses.field(
        default=1e4, metadata={"doc": "RLS initial P = (p0/s^2) I (eq. 36), as rls"})
    reinit_tol: float = dataclasses.field(
        default=0.1, metadata={"doc": "Remark 4: re-initialise the sigma_y tracker when "
                                       "rho_k / ||K xbar||^2 exceeds this"})
    cg_step: str = dataclasses.field(
        default="exact", metadata={"doc": "step size of the CG eigenvalue tracker: exact "
                                          "(Rayleigh-quotient line search) or paper (eq. 41)"})
    cg_iterations: int = dataclasses.field(
        default=1, metadata={"doc": "CG iterations (eq. 39-41) per sample; fixed work"})
    sigma_u_bound: float | None = dataclasses.field(
        default=None, metadata={"doc": "a-priori upper bound on sigma_u for the projection "
                                       "(Remark 6); default: eq. 50a tracked from the data"})
    sigma_y_bound: float | None = dataclasses.field(
        default=None, metadata={"doc": "a-priori upper bound on sigma_y (Remark 6); default: "
                                       "eq. 50b tracked from the data"})

    def validate(self) -> None:
        _check_orders(self, inputs=False)
        _check_zeta(self)
        self.mu_u = check_float("mu_u", self.mu_u, lo=0.0)
        self.step_rule = check_choice("step_rule", self.step_rule, ("normalised", "constant"))
        if self.sigma_u0 is not None:
            self.sigma_u0 = check_float("sigma_u0", self.sigma_u0, lo=0.0)
        if self.n_init is None:
            self.n_init = max(4 * (self.na + self.nb + 1), 20)
        self.n_init = check_int("n_init", self.n_init, lo=self.na + self.nb + 2)
        self.p0 = check_float("p0", self.p0, lo=0.0, lo_open=True)
        self.reinit_tol = check_float("reinit_tol", self.reinit_tol, lo=0.0, lo_open=True)
        self.cg_step = check_choice("cg_step", self.cg_step, ("exact", "paper"))
        self.cg_iterations = check_int("cg_iterations", self.cg_iterations, lo=1, hi=16)
        for name in ("sigma_u_bound", "sigma_y_bound"):
            if getattr(self, name) is not None:
                setattr(self, name, check_float(name, getattr(self, name), lo=0.0,
                                                lo_open=True))


@register
class RFS(_ArxExample, Estimator):
    """Gradient-based recursive Frisch scheme (RFS paper sections 4.2-4.4, Appendix A).

    Bias-compensated RLS (eq. 34-36), conjugate-gradient tracking of
    ``sigma_y = lambda_min(A_k)`` (eq. 37-42), steepest descent on ``sigma_u``
    (eq. 43-48), projection (Remark 6, eq. 49-50), oscillation detection and
    re-initialisation (Remark 4). Fixed O(n^2) work per sample, no
    eigen-decomposition or inverse after the initialisation.
    """

    kind = "rfs"
    ConfigClass = RfsConfig
    row_recursive = True
    columns = "u, y (one row per time step)"
    invalid_configs = [c for c in _ORDER_ERRORS if "n_inputs" not in c[0]] + [
        ({"n_zeta": 4}, "n_zeta"),
        ({"mu_u": -0.1}, "mu_u"),
        ({"sigma_u0": -1.0}, "sigma_u0"),
        ({"n_init": 3}, "n_init"),
        ({"p0": 0.0}, "p0"),
        ({"reinit_tol": 0.0}, "reinit_tol"),
        ({"sigma_u_bound": 0.0}, "sigma_u_bound"),
        ({"sigma_y_bound": -2.0}, "sigma_y_bound"),
        ({"cg_step": "newton"}, "cg_step"),
        ({"cg_iterations": 0}, "cg_iterations"),
        ({"step_rule": "adam"}, "step_rule"),
    ]

    @property
    def width(self) -> int:
        return 2

    def _init_state(self) -> None:
        c = self.config
        self.layout = Layout(c.na, c.nb, 1, c.nb + c.n_zeta)
        idx, sign = self.layout.phibar()
        zidx = self.layout.zeta(c.n_zeta)
        self.gather = np.r_[idx, zidx]
        self.gsign = np.r_[sign, np.ones(zidx.size)]
        self.core = RFSCore(c.na, c.nb, c.n_zeta, c.forgetting, c.mu_u, c.sigma_u0, c.n_init,
                            c.p0, c.reinit_tol, c.sigma_u_bound, c.sigma_y_bound,
                            c.cg_step, c.cg_iterations, c.step_rule)
        self.hist = np.zeros((0, 2))

    def regressors(self, x: np.ndarray) -> np.ndarray:
        """Stacked ``[phibar_k, zeta_k]`` (eq. 6d, 21) of the complete windows in ``x``."""
        raw = np.concatenate([self.hist, x]) if self.hist.size else x
        wins = self.layout.windows(raw)
        return np.ascontiguousarray(wins[:, self.gather] * self.gsign)

    def _update(self, x: np.ndarray, sigma_u: np.ndarray | None = None) -> None:
        raw = np.concatenate([self.hist, x]) if self.hist.size else x
        regs = self.regressors(x)
        if regs.shape[0]:
            saved = self.core.get_state()
            try:
                if sigma_u is not None:
                    sigma_u = np.asarray(sigma_u, dtype=np.float64)[-regs.shape[0]:]
                self.core.run(regs, sigma_u)
            except BaseException:
                self.core.set_state(saved)
                raise
        self.hist = np.array(raw[-self.layout.L:])

    def update_with_sigma_u(self, rows: Any, sigma_u: Any) -> None:
        """Like ``update`` but with ``sigma_u`` given per row instead of eq. 43-48.

        The RFS paper's section 5 experiment: the recursion uses the exact
        scheme's input noise variance, so the ``sigma_y`` gap measures the
        accuracy of the eigenvalue tracking alone.
        """
        from .base import check_rows

        x = check_rows(rows, self.width)
        su = np.asarray(sigma_u, dtype=np.float64).reshape(-1)
        if su.shape[0] != x.shape[0] or not np.isfinite(su).all():
            raise ValueError("sigma_u needs one finite value per row")
        self._update(x, su)
        self.samples += x.shape[0]

    def _estimate(self) -> dict[str, Any]:
        c = self.config
        core = self.core
        need = self.layout.L + c.n_init
        if not core.ready:
            if core.init_failures:
                return _not_ready("covariance singular: Sigma_phibar is not positive definite "
                                  "(constant or not persistently exciting input?)",
                                  ["singular_covariance"], regressors=int(core.count))
            return _not_ready(f"initialising: needs {need} rows (na={c.na}, nb={c.nb}, "
                              f"n_zeta={c.n_zeta}, n_init={c.n_init}); has {self.samples}",
                              regressors=int(core.count))
        out: dict[str, Any] = {
            "ready": True,
            "theta": core.theta.tolist(),
            "sigma_y": float(core.sy),
            "sigma_u": float(core.su),
            "sigma_u_max": float(core.sig[0]),
            "sigma_y_max": float(core.sig[1]),
            "theta_ls": core.theta_ls.tolist(),
            "cost": float(core.cost),
            "gradient": float(core.grad),
            "rho": float(core.rho),
            "rho_rel": float(core.rho_rel),
            "reinits": int(core.reinits),
            "projections": int(core.projections),
            "regressors": int(core.count),
        }
        flags = []
        if core.degenerate:
            flags.append(f"degenerate_steps:{core.degenerate}")
        if core.init_failures:
            flags.append(f"init_retries:{core.init_failures}")
        if flags:
            out["flags"] = flags
        return out

    def _get_state(self) -> dict[str, Any]:
        return {"core": self.core.get_state(), "hist": self.hist.copy()}

    def _set_state(self, data: dict[str, Any]) -> None:
        self.core.set_state(data["core"])
        self.hist = np.array(data["hist"], dtype=np.float64).reshape(-1, 2)
