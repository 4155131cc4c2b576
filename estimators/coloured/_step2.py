"""Step 2 of the coloured-output-noise Frisch scheme: the output-noise covariances.

``rho_y = [r(0) .. r(na)]`` from eq. (37)-(43): the affine family
``rho = alpha N + H^+ h`` of eq. (38)-(40), ``varsigma(alpha)`` of eq. (41) with
``B_k`` of eq. (21), the feasible set ``0 < T(rho_y) < Sigma_y - Sigma_yu
Sigma_u^-1 Sigma_uy`` of eq. (63) and its ``alpha`` interval, and the offline
solution of ``J_k = sigma_u - varsigma(alpha) = 0`` (eq. 42-43). The recursive
kind's Newton step on ``alpha`` (eq. 58-60) uses the same pieces. Reference and
notation: ``_moments``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

# scipy is imported inside the functions that use it: importing it costs
# ~75 MB of RSS, which a daemon whose sessions never call them need not pay.
from ._linalg import _chol, _inv, _is_pd, _lmax, _lmin, _solve
from ._moments import Blocks

# grid size of the global search of the offline Step 2 over alpha
ALPHA_GRID = 41


# ----------------------------------------------------------------- step 2
@dataclasses.dataclass
class Affine:
    """The affine family of eq. (39)-(40): ``rho = alpha N + H^+ h``."""

    H: np.ndarray
    h: np.ndarray
    N: np.ndarray
    rho0: np.ndarray
    T1: np.ndarray   # toeplitz(N)
    T0: np.ndarray   # toeplitz(rho0)


def step2_affine(bl: Blocks, theta: np.ndarray) -> Affine:
    """Build ``H_k``, ``h_k`` of eq. (39) from eq. (38) and its null space (eq. 40).

    Row ``j`` (``j = 1..na``) of eq. (38) reads
    ``sum_{m=0}^{na} a_bar_m r(|j - m|) = h_j`` with ``a_bar = [1, a]`` and
    ``h = [Sigma_phi_y  Sigma_phi_y_phi_u] theta - xi_phi_y_y``. The null vector
    is signed so that its ``r(0)`` entry is non-negative (``alpha`` keeps its meaning
    from one sample to the next); ``H^+ h = H^T (H H^T)^-1 h``.
    """
    lay = bl.lay
    na = lay.na
    abar = np.empty(na + 1)
    abar[0] = 1.0
    abar[1:] = theta[:na]
    H = lay.H_idx @ abar
    # rows of phi_y inside z are 1..na; xi_{phi_y y} = -E[phi_y z_0]
    C = bl.C
    h = C[1:na + 1][:, lay.phi] @ theta + C[1:na + 1, 0]
    if na == 1:
        N = np.array([1.0, -H[0, 0]])
    else:
        _, _, vt = np.linalg.svd(H)
        N = vt[-1].copy()
        if N[0] < 0 or (N[0] == 0.0 and N[np.argmax(np.abs(N))] < 0):
            N = -N
    N = N / math.sqrt(float(N @ N))
    try:
        rho0 = H.T @ _solve(H @ H.T, h)
    except np.linalg.LinAlgError:
        rho0 = np.linalg.lstsq(H, h, rcond=None)[0]
    return Affine(H=H, h=h, N=N, rho0=rho0, T1=lay.toeplitz(N), T0=lay.toeplitz(rho0))


def schur_y(bl: Blocks) -> np.ndarray | None:
    """Upper bound of eq. (63): ``Sigma_ybar - Sigma_ybar_u Sigma_u^-1 Sigma_u_ybar``."""
    if not _is_pd(bl.Su):
        return None
    Sy = bl.Sybar - bl.Syu @ _solve(bl.Su, bl.Syu.T)
    return 0.5 * (Sy + Sy.T)


def varsigma(bl: Blocks, aff: Affine, alpha: float) -> float | None:
    """``varsigma_k(alpha) = lambda_min(B_k(alpha))`` of eq. (41) with eq. (21)."""
    F = bl.Sybar - (aff.T0 + alpha * aff.T1)
    if not _is_pd(F):
        return None
    Bm = bl.Su - bl.Syu.T @ _solve(F, bl.Syu)
    val = _lmin(Bm)
    return val if math.isfinite(val) else None


def feasible(aff: Affine, Sy: np.ndarray, alpha: float) -> bool:
    """Eq. (63): ``0 < T(rho(alpha)) < Sy``."""
    T = aff.T0 + alpha * aff.T1
    return _is_pd(T) and _is_pd(Sy - T)


def _gen_interval(T0: np.ndarray, T1: np.ndarray, Sy: np.ndarray) -> tuple[float, float] | None:
    """``{alpha : 0 < T0 + alpha T1 < Sy}`` when ``T1`` is positive definite.

    With ``T1 = L L^T``: ``alpha > lambda_max(-L^-1 T0 L^-T)`` and
    ``alpha < lambda_min(L^-1 (Sy - T0) L^-T)``.
    """
    L = _chol(T1)
    if L is None:
        return None
    Li = _inv(L)
    lo = _lmax(-(Li @ T0 @ Li.T))
    hi = _lmin(Li @ (Sy - T0) @ Li.T)
    return (lo, hi) if hi > lo else None


def _interval_from(aff: Affine, Sy: np.ndarray, alpha_f: float) -> tuple[float, float] | None:
    """Exact feasible interval of eq. (63) around a feasible ``alpha_f``.

    ``T(alpha_f + t) = L (I + t M) L^T`` with ``M = L^-1 T1 L^-T``: positive definite
    iff ``1 + t mu > 0`` for every eigenvalue ``mu`` of ``M``; the same for
    ``Sy - T``.
    """
    lo, hi = -math.inf, math.inf
    T = aff.T0 + alpha_f * aff.T1
    for base, sign in ((T, 1.0), (Sy - T, -1.0)):
        L = _chol(base)
        if L is None:
            return None
        Li = _inv(L)
        M = sign * (Li @ aff.T1 @ Li.T)
        mu = np.linalg.eigvalsh(0.5 * (M + M.T))
        for m in mu:
            if m > 0:
                lo = max(lo, -1.0 / m)
            elif m < 0:
                hi = min(hi, -1.0 / m)
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return None
    return alpha_f + lo, alpha_f + hi


def alpha_interval(aff: Affine, Sy: np.ndarray) -> tuple[float, float] | None:
    """Feasible ``alpha`` interval of eq. (63), or ``None`` when it is empty.

    Closed form when ``toeplitz(N)`` is definite (:func:`_gen_interval`; always so
    for ``na = 1`` with a stable ``A``). Otherwise ``min(lambda_min(T),
    lambda_min(Sy - T))`` is concave in ``alpha`` (``T`` is affine in it), so a bounded
    scalar search finds a feasible point if there is one, and
    :func:`_interval_from` gives the exact ends; ``alpha`` is bounded by
    ``|alpha| <= ||rho|| <= sqrt(na+1) max diag(Sy)``.
    """
    from scipy import optimize
    if _is_pd(aff.T1):
        return _gen_interval(aff.T0, aff.T1, Sy)
    if _is_pd(-aff.T1):
        iv = _gen_interval(aff.T0, -aff.T1, Sy)
        return None if iv is None else (-iv[1], -iv[0])
    R = math.sqrt(aff.N.size) * float(np.max(np.diag(Sy))) + float(np.abs(aff.rho0).sum())
    if not (math.isfinite(R) and R > 0):
        return None

    def neg_margin(a: float) -> float:
        T = aff.T0 + a * aff.T1
        return -min(_lmin(T), _lmin(Sy - T))

    res = optimize.minimize_scalar(neg_margin, bounds=(-R, R), method="bounded",
                                   options={"xatol": 1e-10 * R})
    a_f = float(res.x)
    if neg_margin(a_f) >= 0.0:
        return None
    return _interval_from(aff, Sy, a_f)


@dataclasses.dataclass
class Step2:
    alpha: float | None
    rho: np.ndarray | None
    J: float | None
    flags: list[str]


def step2_offline(bl: Blocks, theta: np.ndarray, sigma: float) -> Step2:
    """Solve eq. (42): ``varsigma(alpha) = sigma_u`` on the feasible set of eq. (63).

    A grid of ``ALPHA_GRID`` interior points of the feasible interval locates the
    sign changes of ``J_k = sigma_u - varsigma(alpha)`` (eq. 43); the root is refined
    by Brent's method. With no sign change, ``|J_k|`` is minimised instead (flag
    ``rho_y_no_root``).
    """
    from scipy import optimize
    flags: list[str] = []
    aff = step2_affine(bl, theta)
    Sy = schur_y(bl)
    if Sy is None:
        return Step2(None, None, None, ["rho_y_infeasible"])
    iv = alpha_interval(aff, Sy)
    if iv is None:
        return Step2(None, None, None, ["rho_y_infeasible"])
    lo, hi = iv
    width = hi - lo
    grid = lo + width * (np.arange(1, ALPHA_GRID + 1) / (ALPHA_GRID + 1))

    def g(a: float) -> float:
        v = varsigma(bl, aff, a)
        return math.nan if v is None else sigma - v

    vals = np.array([g(float(a)) for a in grid])
    ok = np.isfinite(vals)
    roots: list[float] = []
    for i in range(ALPHA_GRID - 1):
        if ok[i] and ok[i + 1] and (vals[i] == 0.0 or vals[i] * vals[i + 1] < 0.0):
            if vals[i] == 0.0:
                roots.append(float(grid[i]))
            else:
                roots.append(optimize.brentq(g, float(grid[i]), float(grid[i + 1]),
                                             xtol=1e-15 * max(1.0, abs(width)),
                                             rtol=4 * np.finfo(float).eps))
    if roots:
        if len(roots) > 1:
            flags.append("rho_y_multiple_roots")
        alpha = roots[0]
    else:
        if not ok.any():
            return Step2(None, None, None, ["rho_y_infeasible"])
        i = int(np.nanargmin(np.where(ok, np.abs(vals), np.inf)))
        a_lo = float(grid[max(i - 1, 0)]) if i > 0 else lo + 1e-9 * width
        a_hi = float(grid[min(i + 1, ALPHA_GRID - 1)]) if i < ALPHA_GRID - 1 \
            else hi - 1e-9 * width

        def absg(a: float) -> float:
            v = g(a)
            return math.inf if math.isnan(v) else abs(v)

        res = optimize.minimize_scalar(absg, bounds=(a_lo, a_hi), method="bounded",
                                       options={"xatol": 1e-12 * max(1.0, abs(width))})
        alpha = float(res.x) if absg(float(res.x)) <= abs(vals[i]) else float(grid[i])
        flags.append("rho_y_no_root")
    J = g(alpha)
    rho = alpha * aff.N + aff.rho0
    return Step2(alpha=alpha, rho=rho, J=None if math.isnan(J) else J, flags=flags)
