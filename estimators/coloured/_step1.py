"""Step 1 of the coloured-output-noise Frisch scheme and the identifiability test.

``sigma_u_max`` (Remark 1, eq. 47, from ``B_k`` of eq. 21), the cost ``V_k`` of
eq. (32)-(36) with ``theta`` by eq. (34) and its derivatives ``V'``, ``V''``
(Appendices A-B, eq. 64-68; the recursive kind's Newton step of eq. 46 uses
them), the offline global minimisation of ``V_k`` over ``0 <= sigma_u <=
sigma_u_max`` (eq. 35, 47), and the local identifiability of ``(theta, sigma_u)``
from the Step 1 equations (eq. 29). Reference and notation:
``_moments``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

# scipy is imported inside the functions that use it: importing it costs
# ~75 MB of RSS, which a daemon whose sessions never call them need not pay.
from ._linalg import _inv, _is_pd, _lmin, _solve
from ._moments import Blocks

# grid size of the global search of the offline Step 1 over sigma_u
SIGMA_GRID = 41


# ----------------------------------------------------------------- step 1
def sigma_max(bl: Blocks) -> float | None:
    """Largest admissible ``sigma_u`` (Remark 1, eq. 47).

    ``lambda_min`` of ``B_k`` (eq. 21) with zero output noise: the largest
    ``sigma`` with ``Sigma_phi_bar - diag(0, sigma I)`` positive semidefinite
    (Beghelli et al. 1990). ``None`` when ``Sigma_phi_bar_y`` is not positive definite.
    """
    if not _is_pd(bl.Sybar):
        return None
    Bm = bl.Su - bl.Syu.T @ _solve(bl.Sybar, bl.Syu)
    val = _lmin(Bm)
    return val if math.isfinite(val) else None


@dataclasses.dataclass
class VEval:
    """``V_k`` of eq. (36) and its derivatives (Appendices A-B) at one ``sigma``."""

    V: float
    theta: np.ndarray   # eq. (34): G^+ xi
    dV: float
    d2V: float


def v_eval(bl: Blocks, sigma: float, jbar: np.ndarray) -> VEval | None:
    """Evaluate ``V_k(sigma)`` (eq. 36), ``V'`` (eq. 66) and ``V''`` (eq. 67).

    With ``G = Sigma_dphi - sigma J_bar`` (eq. 32), ``f = G^T xi``, ``F = G^T G``
    (eq. 64): ``theta = F^-1 f``, ``V = ||G theta - xi||^2``,
    ``f' = -J_bar^T xi`` (65a), ``F' = -(J_bar^T G + G^T J_bar)`` (65b, whose
    off-diagonal blocks carry a minus sign the paper's print lost),
    ``F'' = 2 J_bar^T J_bar`` (68b), and, written with ``theta``,
    ``V' = -2 f'^T theta + theta^T F' theta`` and
    ``V'' = -2 w^T F^-1 w + theta^T F'' theta`` with ``w = f' - F' theta``
    (eq. 66-68 after expanding ``F^-1'`` and ``F^-1''``).
    Returns ``None`` when ``G`` loses column rank.
    """
    na, nb = bl.lay.na, bl.lay.nb
    G = bl.Sdp - sigma * jbar
    f = G.T @ bl.xi
    F = G.T @ G
    try:
        Finv = _inv(F)
    except np.linalg.LinAlgError:
        return None
    theta = Finv @ f
    if not np.all(np.isfinite(theta)):
        return None
    r = G @ theta - bl.xi
    V = float(r @ r)
    df = np.zeros(na + nb)
    df[na:] = -bl.xi[:nb]                 # f' = -J_bar^T xi
    JG = np.zeros_like(F)
    JG[na:] = G[:nb]                      # J_bar^T G
    dF = -(JG + JG.T)
    dFt = dF @ theta
    dV = float(-2.0 * (df @ theta) + theta @ dFt)
    w = df - dFt
    tb = theta[na:]
    d2V = float(-2.0 * (w @ (Finv @ w)) + 2.0 * (tb @ tb))   # theta^T F'' theta
    return VEval(V=V, theta=theta, dV=dV, d2V=d2V)


@dataclasses.dataclass
class Step1:
    sigma: float
    theta: np.ndarray
    V: float
    smax: float
    at_bound: bool


def step1_offline(bl: Blocks, smax: float, jbar: np.ndarray) -> Step1 | None:
    """Global minimisation of ``V_k`` over ``0 <= sigma <= sigma_max`` (eq. 35, 47).

    A grid of ``SIGMA_GRID`` points locates the global minimum; it is then
    refined as a root of ``V'`` (Appendix A) by Brent's method in the adjacent
    grid cells, or taken at a bound of eq. (47) when ``V'`` points outwards.
    ``theta`` then follows from eq. (34).
    """
    from scipy import optimize
    grid = np.linspace(0.0, smax, SIGMA_GRID)
    vals = []
    for s in grid:
        ev = v_eval(bl, float(s), jbar)
        vals.append(ev.V if ev is not None else math.inf)
    vals_a = np.asarray(vals)
    if not np.isfinite(vals_a).any():
        return None
    j = int(np.argmin(vals_a))

    def dv(s: float) -> float:
        ev = v_eval(bl, s, jbar)
        return ev.dV if ev is not None else math.nan

    def vv(s: float) -> float:
        ev = v_eval(bl, s, jbar)
        return ev.V if ev is not None else math.inf

    best = float(grid[j])
    lo = float(grid[max(j - 1, 0)])
    hi = float(grid[min(j + 1, SIGMA_GRID - 1)])
    d_lo, d_mid, d_hi = dv(lo), dv(best), dv(hi)
    sigma = best
    tol = {"xtol": 1e-15, "rtol": 4 * np.finfo(float).eps}
    if j > 0 and math.isfinite(d_lo) and math.isfinite(d_mid) and d_lo < 0.0 <= d_mid:
        sigma = optimize.brentq(dv, lo, best, **tol)
    elif j < SIGMA_GRID - 1 and math.isfinite(d_mid) and math.isfinite(d_hi) \
            and d_mid <= 0.0 < d_hi:
        sigma = optimize.brentq(dv, best, hi, **tol)
    elif 0 < j < SIGMA_GRID - 1:  # noisy derivative: bounded scalar search on V
        res = optimize.minimize_scalar(vv, bounds=(lo, hi), method="bounded",
                                       options={"xatol": 1e-12})
        if vv(float(res.x)) < vals_a[j]:
            sigma = float(res.x)
    ev = v_eval(bl, sigma, jbar)
    if ev is None:
        return None
    at_bound = sigma <= 0.0 or sigma >= smax
    return Step1(sigma=float(sigma), theta=ev.theta, V=ev.V, smax=smax, at_bound=at_bound)


# ------------------------------------------------------- identifiability
@dataclasses.dataclass
class Ident:
    identifiable: bool
    reason: str
    se_sigma: float | None
    se_theta: np.ndarray | None
    cond: float | None


def identifiability(bl: Blocks, theta: np.ndarray, sigma: float, smax: float,
                    n_eff: float, ratio: float, jbar: np.ndarray) -> Ident:
    """Local identifiability of ``(theta, sigma_u)`` from the Step 1 equations (eq. 29).

    The estimating equations ``g = (Sigma_dphi - sigma J_bar) theta - xi`` have the
    Jacobian ``K = [G, -J_bar theta]`` in ``(theta, sigma_u)``. ``K`` is rank
    deficient exactly when Step 1 cannot separate ``sigma_u`` from ``b`` (e.g. a
    white input with ``na = nb = 1``: only ``b_1 (var u - sigma_u)`` is fixed). The
    first-order (sandwich) covariance is
    ``(K^T K)^-1 K^T Omega K (K^T K)^-1`` with
    ``Omega = (s_eps^2 Sigma_dbar + m m^T) / n_eff``, ``m = sigma J_bar theta``,
    ``s_eps^2 = [1 theta]^T Sigma_phibar [1 theta]`` (Gaussian fourth moments,
    serial correlation of ``delta_bar_i eps_i`` neglected). ``sigma_u`` is called
    identifiable when ``se(sigma_u) <= ratio * sigma_max``: the data pin it to a
    fraction of its admissible range (eq. 47).
    """
    G = bl.Sdp - sigma * jbar
    K = np.hstack([G, -(jbar @ theta)[:, None]])
    scale = np.linalg.norm(K, axis=0)
    if not np.all(scale > 0):
        return Ident(False, "a column of the Step 1 Jacobian is zero", None, None, None)
    sv = np.linalg.svd(K / scale, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    if not math.isfinite(cond) or cond > 1e12:
        return Ident(False, "Step 1 equations are rank deficient: sigma_u and b cannot be "
                     "separated", None, None, None if not math.isfinite(cond) else cond)
    tb = np.concatenate([[1.0], theta])
    s_eps2 = max(float(tb @ bl.Sphibar @ tb), 0.0)
    m = sigma * (jbar @ theta)
    Omega = (s_eps2 * bl.Sdd + np.outer(m, m)) / max(n_eff, 1.0)
    Kn = K / scale
    try:
        KtK_inv = np.linalg.inv(Kn.T @ Kn)
    except np.linalg.LinAlgError:
        return Ident(False, "Step 1 equations are rank deficient", None, None, cond)
    A = KtK_inv @ Kn.T
    cov = (A @ Omega @ A.T) / np.outer(scale, scale)
    var = np.diag(cov)
    if not np.all(np.isfinite(var)):
        return Ident(False, "standard errors are not finite", None, None, cond)
    se = np.sqrt(np.maximum(var, 0.0))
    se_sigma = float(se[-1])
    if se_sigma > ratio * smax:
        return Ident(False, f"sigma_u is not determined by the data: standard error "
                     f"{se_sigma:.3g} exceeds {ratio:g} x sigma_u_max = {ratio * smax:.3g} "
                     f"(flat V_k; e.g. white input with na = nb = 1)",
                     se_sigma, se[:-1], cond)
    return Ident(True, "", se_sigma, se[:-1], cond)
