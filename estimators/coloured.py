"""Frisch scheme for coloured output noise: kinds ``frisch-coloured`` and ``rfs-coloured``.

Reference: J. G. Linden and K. J. Burnham, "A recursive Frisch scheme algorithm
for coloured output noise", ICINCO 2008 (``papers/rfs-coloured-output-noise.txt``),
after T. Söderström, "Extending the Frisch scheme for errors-in-variables
identification to correlated output noise", IJACSP 22(1), 2008.

Model (eq. 1-3): ``A(q^-1) y0 = B(q^-1) u0``, ``u = u0 + u~`` with white ``u~`` of
variance ``sigma_u`` (A5a), ``y = y0 + y~`` with coloured ``y~`` of unknown
auto-covariances ``r(0), r(1), ...`` (A5b). Rows are ``[u_i, y_i]``.

* ``frisch-coloured`` -- the offline two-step scheme of §3.2 evaluated on the
  recursively updated covariances (eq. 44-45): Step 1 minimises ``V_k``
  (eq. 33-36) over ``0 <= sigma_u <= sigma_u_max`` (eq. 47), ``theta`` by eq. (34);
  Step 2 gives ``rho_y = [r(0) .. r(na)]`` from eq. (37-43).
* ``rfs-coloured`` -- the recursive scheme of §4: one Newton step on ``sigma_u``
  per sample (eq. 46, Appendices A-B), bias-compensated recursive IV for
  ``theta`` (eq. 48-57), one Newton step on ``alpha`` per sample (eq. 58-60,
  Appendix C), projections of Remark 1 (eq. 47) and eq. (63).

Both report whether the data identify ``sigma_u`` (see
:func:`estimators.col_core.identifiability`): with a white input and
``na = nb = 1`` Step 1 only fixes ``b_1 (var u - sigma_u)``, and the estimate then
says ``identifiable: false`` and withholds ``theta``, ``sigma_u`` and ``rho_y``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from scipy import signal

from . import col_core as cc
from .base import Config, Estimator, check_float, check_int
from .errors import ConfigError, RowsError
from .registry import register

# paper eq. (61)-(62) example
EXAMPLE_A = (-0.8,)
EXAMPLE_B = (2.0,)
EXAMPLE_SIGMA_U = 1.0
EXAMPLE_NOISE_POLE = 0.7     # y~ = v / (1 - 0.7 q^-1), var v = 1
EXAMPLE_INPUT_POLE = 0.5     # u0 = AR(1) with this pole, unit variance (identifiable)
_BURN_IN = 500


def example_system(na: int, nb: int) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)`` of the simulated plant: the paper's eq. (61) for ``na = nb = 1``.

    Other orders get a stable plant with real poles ``0.8, -0.5, 0.6, -0.3, ...``
    and ``b = [2, -1, 0.5, ...]`` (no common factors with ``A``).
    """
    if na == 1 and nb == 1:
        return np.array(EXAMPLE_A), np.array(EXAMPLE_B)
    base = [0.8, -0.5, 0.6, -0.3, 0.4, -0.2, 0.3, -0.1]
    poles = [base[i % len(base)] * (0.97 ** (i // len(base))) for i in range(na)]
    a = np.poly(poles)[1:]
    b = 2.0 * (-0.5) ** np.arange(nb)
    return a, b


def coloured_rows(n_rows: int, rng: np.random.Generator, white_input: bool = False,
                  na: int = 1, nb: int = 1) -> np.ndarray:
    """Rows ``[u, y]`` of the paper's example (eq. 61-62), ``n_rows x 2``.

    ``a1 = -0.8``, ``b1 = 2``, ``sigma_u = 1``, ``y~ = v / (1 - 0.7 q^-1)`` with unit
    ``var v`` (``r(0) = 1.96``, ``r(1) = 1.372``). The noise-free input ``u0`` has
    unit variance: white (as the paper states -- then ``sigma_u`` is *not*
    identifiable for ``na = nb = 1``) or, by default, AR(1) with pole 0.5
    (identifiable). Other ``na, nb`` use :func:`example_system`.
    """
    n_rows = int(n_rows)
    total = n_rows + _BURN_IN
    if white_input:
        u0 = rng.standard_normal(total)
    else:
        p = EXAMPLE_INPUT_POLE
        u0 = signal.lfilter([1.0], [1.0, -p], math.sqrt(1.0 - p * p) * rng.standard_normal(total))
    a, b = example_system(na, nb)
    y0 = signal.lfilter(np.concatenate([[0.0], b]), np.concatenate([[1.0], a]), u0)
    ynoise = signal.lfilter([1.0], [1.0, -EXAMPLE_NOISE_POLE], rng.standard_normal(total))
    unoise = math.sqrt(EXAMPLE_SIGMA_U) * rng.standard_normal(total)
    rows = np.column_stack([u0 + unoise, y0 + ynoise])[_BURN_IN:]
    return np.ascontiguousarray(rows)


def true_rho(na: int) -> np.ndarray:
    """``[r(0) .. r(na)]`` of the AR(1) output noise of eq. (62)."""
    p = EXAMPLE_NOISE_POLE
    return p ** np.arange(na + 1) / (1.0 - p * p)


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


def _check_magnitude(x: np.ndarray) -> None:
    if float(np.abs(x).max()) > cc.MAX_ABS:
        raise RowsError(f"values beyond {cc.MAX_ABS:g} would overflow the covariances",
                        code="degenerate")


class _ColouredBase(Estimator):
    """Shared bookkeeping: the weighted covariance of ``z_i`` (eq. 44-45)."""

    ConfigClass = ColouredConfig
    columns = "u, y"
    invalid_configs = _INVALID

    @property
    def width(self) -> int:
        return 2

    @property
    def lay(self) -> cc.Layout:
        return self._lay

    def _init_state(self) -> None:
        cfg = self.config
        self._lay = cc.Layout(cfg.na, cfg.nb, cfg.l)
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


@register
class FrischColoured(_ColouredBase):
    """Offline two-step Frisch scheme for coloured output noise (Linden & Burnham 2008, §3.2).

    ``update`` only accumulates the covariances of eq. (44) (``O(n^2)`` per row);
    ``estimate`` solves Step 1 (eq. 33-36, global grid + Brent on ``V'``) and
    Step 2 (eq. 37-43) on the current covariances.
    """

    kind = "frisch-coloured"
    row_recursive = True

    def _update(self, x: np.ndarray) -> None:
        _check_magnitude(x)
        z = self._lay.regressors(self.hist, x)
        S, W, W2 = cc.accumulate(self.S, self.W, self.W2, z, self.config.forgetting)
        hist = self._new_hist(x)
        self.S, self.W, self.W2, self.hist = S, W, W2, hist
        self.count += z.shape[0]

    def _estimate(self) -> dict[str, Any]:
        try:
            return solve_offline(self.S, self.W, self.W2, self.count, self._lay, self._jbar,
                                 self.config.identifiability_ratio, self.min_regressors)
        except np.linalg.LinAlgError as exc:  # pragma: no cover - numerically degenerate
            return self._not_ready(f"numerical failure in the two-step solve: {exc}")

    def _get_state(self) -> dict[str, Any]:
        return self._base_state()

    def _set_state(self, data: dict[str, Any]) -> None:
        self._set_base_state(data)


def solve_offline(S: np.ndarray, W: float, W2: float, count: int, lay: cc.Layout,
                  jbar: np.ndarray, ratio: float, min_regressors: int) -> dict[str, Any]:
    """The offline two-step estimate of §3.2 from weighted sums ``S, W, W2``."""
    base = {"regressors": int(count), "theta": None, "sigma_u": None, "rho_y": None,
            "identifiable": False}
    if count < min_regressors or W <= 0:
        reason = f"need {min_regressors} complete regressors, have {count}"
        return {**base, "ready": False, "reason": reason, "identifiability_reason": reason}
    bl = cc.blocks(S, W, lay)
    smax = cc.sigma_max(bl)
    if smax is None or smax <= 0.0:
        reason = "no admissible sigma_u (eq. 47): sigma_u_max <= 0 or Sigma_phi_bar_y singular"
        return {**base, "ready": False, "reason": reason, "identifiability_reason": reason}
    st1 = cc.step1_offline(bl, smax, jbar)
    if st1 is None:
        reason = "Step 1 has no solution: G_k (eq. 32) is rank deficient"
        return {**base, "ready": False, "reason": reason, "identifiability_reason": reason,
                "sigma_u_max": smax}
    n_eff = W * W / W2
    idf = cc.identifiability(bl, st1.theta, st1.sigma, smax, n_eff, ratio, jbar)
    flags: list[str] = []
    if st1.at_bound:
        flags.append("sigma_u_at_bound")
    xi2 = float(bl.xi @ bl.xi)
    out: dict[str, Any] = {
        **base,
        "ready": True,
        "identifiable": idf.identifiable,
        "identifiability_reason": idf.reason,
        "V_k": st1.V,
        "V_rel": st1.V / xi2 if xi2 > 0 else None,
        "sigma_u_max": smax,
        "se_sigma_u": idf.se_sigma,
        "se_theta": idf.se_theta,
        "instrument_cond": idf.cond,
        "n_eff": n_eff,
        "J_k": None,
        "alpha": None,
    }
    if not idf.identifiable:
        flags.append("not_identifiable")
        out["flags"] = flags
        return out
    st2 = cc.step2_offline(bl, st1.theta, st1.sigma)
    flags += st2.flags
    out.update({"theta": st1.theta, "sigma_u": st1.sigma, "rho_y": st2.rho,
                "J_k": st2.J, "alpha": st2.alpha, "flags": flags})
    return out





# ------------------------------------------------------------------ recursive
@register
class RfsColoured(_ColouredBase):
    """Recursive Frisch scheme for coloured output noise (Linden & Burnham 2008, §4).

    Per sample, after the covariance update of eq. (44)-(45):

    1. one Newton step on ``sigma_u`` (eq. 46) with ``V'``, ``V''`` of Appendices
       A-B at ``sigma_u^{k-1}``, projected onto ``[0, sigma_u_max]`` (Remark 1,
       eq. 47); where ``V'' <= 0`` a gradient-sign step of ``step_fraction *
       sigma_u_max`` replaces it;
    2. recursive IV (eq. 56) with the scaled ``P_k = [Sigma_delta_phi]^-1`` (eq. 57),
       instruments ``delta_i = [u_{i-1} .. u_{i-na-nb}]``;
    3. bias compensation ``theta_k = theta_IV + sigma_u P_k J theta_{k-1}`` (eq. 55);
    4. one Newton step on ``alpha`` for ``varsigma(alpha) = sigma_u`` (eq. 58-60;
       derivative of Appendix C, eq. 80, at ``theta_{k-1}``), projected onto the
       feasible set ``0 < T(rho_y) < Sigma_y - Sigma_yu Sigma_u^-1 Sigma_uy``
       (eq. 63); ``rho_y`` by eq. (60).

    The recursion starts once ``2 n`` complete regressors are in
    (``n = na + 1 + nb + l``), from ``P = [Sigma_delta_phi]^-1``,
    ``theta = theta_IV``, ``sigma_u = 0`` and ``alpha`` at the middle of its feasible
    interval. Fixed work per sample afterwards.
    """

    kind = "rfs-coloured"
    row_recursive = True
    step_fraction = 0.1

    def _init_state(self) -> None:
        super()._init_state()
        nt = self._lay.n_theta
        self.started = False
        self.P = np.zeros((nt, nt))
        self.theta_iv = np.zeros(nt)
        self.theta = np.zeros(nt)
        self.sigma = 0.0
        self.alpha = 0.0
        # sigma_u fallbacks, alpha projections, RIV resets, numerically skipped steps
        self.counters = np.zeros(4, dtype=np.int64)
        self._jsq = self._jbar[: nt]

    # ---------------------------------------------------------------- state
    def _get_state(self) -> dict[str, Any]:
        out = self._base_state()
        out.update({"started": bool(self.started), "P": self.P.copy(),
                    "theta_iv": self.theta_iv.copy(), "theta": self.theta.copy(),
                    "sigma": float(self.sigma), "alpha": float(self.alpha),
                    "counters": self.counters.copy()})
        return out

    def _set_state(self, data: dict[str, Any]) -> None:
        self._set_base_state(data)
        nt = self._lay.n_theta
        self.started = bool(data["started"])
        self.P = np.array(data["P"], dtype=np.float64).reshape(nt, nt)
        self.theta_iv = np.array(data["theta_iv"], dtype=np.float64).reshape(nt)
        self.theta = np.array(data["theta"], dtype=np.float64).reshape(nt)
        self.sigma = float(data["sigma"])
        self.alpha = float(data["alpha"])
        self.counters = np.array(data["counters"], dtype=np.int64).reshape(4)

    # --------------------------------------------------------------- update
    def _update(self, x: np.ndarray) -> None:
        _check_magnitude(x)
        lay = self._lay
        zs = lay.regressors(self.hist, x)
        lam = self.config.forgetting
        # work on copies; commit at the end (state unchanged if anything raises)
        S, W, W2, count = self.S.copy(), self.W, self.W2, self.count
        st = _RfsVars(self.started, self.P.copy(), self.theta_iv.copy(), self.theta.copy(),
                      self.sigma, self.alpha, self.counters.copy())
        for z in zs:
            W_prev = W
            S *= lam
            S += np.outer(z, z)
            W = lam * W + 1.0
            W2 = lam * lam * W2 + 1.0
            count += 1
            if st.started:
                try:
                    self._step(st, S, W, lam * W_prev, z)
                except np.linalg.LinAlgError:  # keep theta, sigma_u, alpha of k-1
                    st.counters[3] += 1
            elif count >= self.min_regressors:
                self._start(st, S, W)
        self.S, self.W, self.W2, self.count = S, W, W2, count
        self.hist = self._new_hist(x)
        (self.started, self.P, self.theta_iv, self.theta, self.sigma, self.alpha,
         self.counters) = (st.started, st.P, st.theta_iv, st.theta, st.sigma, st.alpha,
                           st.counters)

    def _start(self, st: _RfsVars, S: np.ndarray, W: float) -> None:
        lay = self._lay
        nt = lay.n_theta
        bl = cc.blocks(S, W, lay)
        A = bl.Sdp[:nt]
        if not cc.well_conditioned(A, 1e10):
            return
        smax = cc.sigma_max(bl)
        if smax is None or smax <= 0.0:
            return
        aff = cc.step2_affine(bl, np.linalg.solve(A, bl.xi[:nt]))
        Sy = cc.schur_y(bl)
        iv = cc.alpha_interval(aff, Sy) if Sy is not None else None
        st.P = np.linalg.inv(A)
        st.theta_iv = st.P @ bl.xi[:nt]
        st.theta = st.theta_iv.copy()
        st.sigma = 0.0
        st.alpha = 0.5 * (iv[0] + iv[1]) if iv is not None else 0.0
        st.started = True

    def _step(self, st: _RfsVars, S: np.ndarray, W: float, c: float, z: np.ndarray) -> None:
        """One recursion (steps 1-4 of the class docstring); ``c = (1 - g) / g``."""
        lay = self._lay
        nt = lay.n_theta
        bl = cc.blocks(S, W, lay)
        # ---- Step 1: Newton on sigma_u (eq. 46), projection (eq. 47)
        smax = cc.sigma_max(bl)
        smax = 0.0 if smax is None or smax < 0.0 else smax
        ev = cc.v_eval(bl, st.sigma, self._jbar)
        sigma = st.sigma
        if ev is not None:
            if ev.d2V > 0.0:
                sigma = st.sigma - ev.dV / ev.d2V
            else:
                st.counters[0] += 1
                sigma = st.sigma - math.copysign(self.step_fraction * smax, ev.dV)
        sigma = min(max(sigma, 0.0), smax)
        # ---- RIV (eq. 56) with P scaled as eq. (57)
        delta = z[lay.dbar[:nt]]
        phi = z[lay.phi]
        yk = -z[0]
        Pd = st.P @ delta
        den = c + float(phi @ Pd)
        if abs(den) > 1e-12 * (abs(c) + 1.0):
            L = Pd / den
            st.theta_iv = st.theta_iv + L * (yk - float(phi @ st.theta_iv))
            st.P = (st.P - np.outer(L, phi @ st.P)) * (W / c)
        else:
            st.counters[2] += 1
            if cc.well_conditioned(bl.Sdp[:nt], 1e12):
                st.P = np.linalg.inv(bl.Sdp[:nt])
            st.theta_iv = st.P @ bl.xi[:nt]
        # ---- bias compensation (eq. 55)
        theta_prev = st.theta
        theta = st.theta_iv + sigma * (st.P @ (self._jsq @ theta_prev))
        # ---- Step 2: Newton on alpha (eq. 58-60, Appendix C), projection (eq. 63)
        alpha = st.alpha
        aff = cc.step2_affine(bl, theta)
        Sy = cc.schur_y(bl)
        if Sy is not None:
            iv: tuple[float, float] | None = None
            if not cc.feasible(aff, Sy, alpha):
                iv = cc.alpha_interval(aff, Sy)
                if iv is not None:
                    st.counters[1] += 1
                    alpha = _clip_inside(alpha, iv)
            vs = cc.varsigma(bl, aff, alpha)
            na = lay.na
            abar = np.empty(na + 1)
            abar[0] = 1.0
            abar[1:] = theta_prev[:na]
            tb = theta_prev[na:]
            bb = float(tb @ tb)
            dvs = -float(abar @ aff.T1 @ abar) / bb if bb > 0 else 0.0  # eq. (80)
            if vs is not None and dvs != 0.0 and math.isfinite(dvs):
                cand = alpha + (sigma - vs) / dvs      # eq. (59), Gauss-Newton J''
                if cc.feasible(aff, Sy, cand):
                    alpha = cand
                else:
                    iv = iv if iv is not None else cc.alpha_interval(aff, Sy)
                    if iv is not None:
                        st.counters[1] += 1
                        alpha = _clip_inside(cand, iv)
        if np.all(np.isfinite(theta)) and math.isfinite(alpha):
            st.theta, st.sigma, st.alpha = theta, float(sigma), float(alpha)

    # ------------------------------------------------------------- estimate
    def _estimate(self) -> dict[str, Any]:
        if not self.started:
            reason = (f"recursion starts after {self.min_regressors} complete regressors "
                      f"with an invertible Sigma_delta_phi, have {self.count}")
            return self._not_ready(reason, theta_iv=None)
        lay = self._lay
        bl = cc.blocks(self.S, self.W, lay)
        smax = cc.sigma_max(bl)
        ev = cc.v_eval(bl, self.sigma, self._jbar)
        aff = cc.step2_affine(bl, self.theta)
        vs = cc.varsigma(bl, aff, self.alpha)
        flags: list[str] = []
        if smax is not None and (self.sigma <= 0.0 or self.sigma >= smax):
            flags.append("sigma_u_at_bound")
        if smax is None or smax <= 0.0:
            idf = cc.Ident(False, "no admissible sigma_u (eq. 47)", None, None, None)
        else:
            idf = cc.identifiability(bl, self.theta, self.sigma, smax, self.n_eff,
                                     self.config.identifiability_ratio, self._jbar)
        rho = self.alpha * aff.N + aff.rho0
        xi2 = float(bl.xi @ bl.xi)
        out: dict[str, Any] = {
            "ready": True,
            "regressors": int(self.count),
            "identifiable": idf.identifiable,
            "identifiability_reason": idf.reason,
            "theta": self.theta,
            "theta_iv": self.theta_iv,
            "sigma_u": self.sigma,
            "rho_y": rho,
            "alpha": self.alpha,
            "V_k": ev.V if ev is not None else None,
            "V_rel": ev.V / xi2 if ev is not None and xi2 > 0 else None,
            "J_k": self.sigma - vs if vs is not None else None,
            "sigma_u_max": smax,
            "se_sigma_u": idf.se_sigma,
            "se_theta": idf.se_theta,
            "instrument_cond": idf.cond,
            "n_eff": self.n_eff,
            "sigma_newton_fallbacks": int(self.counters[0]),
            "alpha_projections": int(self.counters[1]),
            "riv_resets": int(self.counters[2]),
            "skipped_steps": int(self.counters[3]),
        }
        if rho[0] <= 0.0:
            flags.append("rho_y0_not_positive")
        if not idf.identifiable:
            flags.append("not_identifiable")
            out.update({"theta": None, "sigma_u": None, "rho_y": None, "alpha": None})
        out["flags"] = flags
        return out


@dataclasses.dataclass
class _RfsVars:
    started: bool
    P: np.ndarray
    theta_iv: np.ndarray
    theta: np.ndarray
    sigma: float
    alpha: float
    counters: np.ndarray


def _clip_inside(alpha: float, iv: tuple[float, float], margin: float = 1e-3) -> float:
    """Project ``alpha`` into the open interval ``iv``, ``margin`` of its width inside."""
    lo, hi = iv
    w = hi - lo
    return min(max(alpha, lo + margin * w), hi - margin * w)
__all__ = ["FrischColoured", "RfsColoured", "coloured_rows", "example_system", "true_rho"]
