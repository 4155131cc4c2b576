"""Kind ``rfs-coloured``: the recursive Frisch scheme (Linden & Burnham 2008, §4).

One Newton step on ``sigma_u`` per sample (eq. 46, Appendices A-B),
bias-compensated recursive IV for ``theta`` (eq. 48-57), one Newton step on
``alpha`` per sample (eq. 58-60, Appendix C), projections of Remark 1 (eq. 47)
and eq. (63). The mathematics is in ``_moments``, ``_step1`` and ``_step2``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ._base import _ColouredBase
from ._linalg import well_conditioned
from ._moments import MAX_ABS, blocks
from ._step1 import Ident, identifiability, sigma_max, v_eval
from ._step2 import alpha_interval, feasible, schur_y, step2_affine, varsigma


# ------------------------------------------------------------------ recursive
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
    max_abs = MAX_ABS
    preload = ("scipy.optimize",)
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
        bl = blocks(S, W, lay)
        A = bl.Sdp[:nt]
        if not well_conditioned(A, 1e10):
            return
        smax = sigma_max(bl)
        if smax is None or smax <= 0.0:
            return
        aff = step2_affine(bl, np.linalg.solve(A, bl.xi[:nt]))
        Sy = schur_y(bl)
        iv = alpha_interval(aff, Sy) if Sy is not None else None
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
        bl = blocks(S, W, lay)
        # ---- Step 1: Newton on sigma_u (eq. 46), projection (eq. 47)
        smax = sigma_max(bl)
        smax = 0.0 if smax is None or smax < 0.0 else smax
        ev = v_eval(bl, st.sigma, self._jbar)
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
            if well_conditioned(bl.Sdp[:nt], 1e12):
                st.P = np.linalg.inv(bl.Sdp[:nt])
            st.theta_iv = st.P @ bl.xi[:nt]
        # ---- bias compensation (eq. 55)
        theta_prev = st.theta
        theta = st.theta_iv + sigma * (st.P @ (self._jsq @ theta_prev))
        # ---- Step 2: Newton on alpha (eq. 58-60, Appendix C), projection (eq. 63)
        alpha = st.alpha
        aff = step2_affine(bl, theta)
        Sy = schur_y(bl)
        if Sy is not None:
            iv: tuple[float, float] | None = None
            if not feasible(aff, Sy, alpha):
                iv = alpha_interval(aff, Sy)
                if iv is not None:
                    st.counters[1] += 1
                    alpha = _clip_inside(alpha, iv)
            vs = varsigma(bl, aff, alpha)
            na = lay.na
            abar = np.empty(na + 1)
            abar[0] = 1.0
            abar[1:] = theta_prev[:na]
            tb = theta_prev[na:]
            bb = float(tb @ tb)
            dvs = -float(abar @ aff.T1 @ abar) / bb if bb > 0 else 0.0  # eq. (80)
            if vs is not None and dvs != 0.0 and math.isfinite(dvs):
                cand = alpha + (sigma - vs) / dvs      # eq. (59), Gauss-Newton J''
                if feasible(aff, Sy, cand):
                    alpha = cand
                else:
                    iv = iv if iv is not None else alpha_interval(aff, Sy)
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
        bl = blocks(self.S, self.W, lay)
        smax = sigma_max(bl)
        ev = v_eval(bl, self.sigma, self._jbar)
        aff = step2_affine(bl, self.theta)
        vs = varsigma(bl, aff, self.alpha)
        flags: list[str] = []
        if smax is not None and (self.sigma <= 0.0 or self.sigma >= smax):
            flags.append("sigma_u_at_bound")
        if smax is None or smax <= 0.0:
            idf = Ident(False, "no admissible sigma_u (eq. 47)", None, None, None)
        else:
            idf = identifiability(bl, self.theta, self.sigma, smax, self.n_eff,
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
