"""Covariance bookkeeping and the two steps of the coloured-output-noise Frisch scheme.

Pure functions shared by :mod:`estimators.coloured` (kinds ``frisch-coloured``
and ``rfs-coloured``). Reference: J. G. Linden and K. J. Burnham, "A recursive
Frisch scheme algorithm for coloured output noise", ICINCO 2008 (``papers/
rfs-coloured-output-noise.txt``), which builds on Söderström (2008).

Notation (paper §2): rows are ``[u_i, y_i]``;
``phi_i = [-y_{i-1} .. -y_{i-na}, u_{i-1} .. u_{i-nb}]`` (eq. 10),
``theta = [a_1 .. a_na, b_1 .. b_nb]`` (eq. 8a) with
``A(q^-1) = 1 + a_1 q^-1 + ...``, instruments ``zeta_i = [u_{i-nb-1} .. u_{i-nb-l}]``
(eq. 24) and ``delta_bar_i = [u_{i-1} .. u_{i-nb-l}]`` (eq. 30).

All sample moments are blocks of one covariance of the stacked vector

    z_i = [-y_i, -y_{i-1}, ..., -y_{i-na}, u_{i-1}, ..., u_{i-nb-l}]

(length ``na + 1 + nb + l``), kept as an exponentially weighted sum
``S_k = lambda S_{k-1} + z_k z_k^T`` with weight ``W_k = lambda W_{k-1} + 1``, so
``S_k / W_k`` is eq. (44) with ``gamma_k = 1 / W_k`` (eq. 45 with ``gamma_1 = 1``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import linalg, optimize

# grid sizes of the global searches (offline Step 1 over sigma_u, Step 2 over alpha)
SIGMA_GRID = 41
ALPHA_GRID = 41


# ----------------------------------------------------------------- layout
@dataclasses.dataclass(frozen=True)
class Layout:
    """Index sets of the blocks of ``z`` (see module docstring)."""

    na: int
    nb: int
    l: int  # noqa: E741 - the paper's name

    @property
    def n(self) -> int:
        return self.na + 1 + self.nb + self.l

    @property
    def history(self) -> int:
        """Past rows needed before the first complete ``z`` (max lag)."""
        return max(self.na, self.nb + self.l)

    @property
    def n_theta(self) -> int:
        return self.na + self.nb

    # index arrays into z
    @property
    def ybar(self) -> np.ndarray:  # phi_bar_y = [-y_i, -y_{i-1}, ..., -y_{i-na}]
        return np.arange(0, self.na + 1)

    @property
    def phi_y(self) -> np.ndarray:
        return np.arange(1, self.na + 1)

    @property
    def phi_u(self) -> np.ndarray:
        return np.arange(self.na + 1, self.na + 1 + self.nb)

    @property
    def dbar(self) -> np.ndarray:  # delta_bar = all input lags 1 .. nb + l
        return np.arange(self.na + 1, self.n)

    @property
    def phi(self) -> np.ndarray:
        return np.concatenate([self.phi_y, self.phi_u])

    @property
    def phibar(self) -> np.ndarray:
        return np.concatenate([self.ybar, self.phi_u])

    def jbar(self) -> np.ndarray:
        """``J_bar`` of eq. (31): ``(nb + l) x (na + nb)``, ``I_nb`` in the top right."""
        out = np.zeros((self.nb + self.l, self.n_theta))
        out[np.arange(self.nb), self.na + np.arange(self.nb)] = 1.0
        return out

    def regressors(self, hist: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Stack ``z_i`` for every new row of ``x`` that has a full history.

        ``hist`` holds the last (at most ``history``) earlier rows ``[u, y]``.
        Returns an ``(m, n)`` array (``m`` may be 0).
        """
        data = np.vstack([hist, x]) if hist.shape[0] else x
        first = self.history  # hist never holds more than ``history`` rows
        if data.shape[0] <= first:
            return np.zeros((0, self.n))
        m = data.shape[0] - first
        t = first + np.arange(m)
        z = np.empty((m, self.n))
        u, y = data[:, 0], data[:, 1]
        for j in range(self.na + 1):
            z[:, j] = -y[t - j]
        for j in range(self.nb + self.l):
            z[:, self.na + 1 + j] = u[t - 1 - j]
        return z


def accumulate(S: np.ndarray, W: float, W2: float, z: np.ndarray,
               lam: float) -> tuple[np.ndarray, float, float]:
    """Add regressors ``z`` (``m x n``) to the weighted sums (eq. 44 unnormalised).

    Returns new ``(S, W, W2)`` with ``S = sum lam^{k-i} z_i z_i^T``,
    ``W = sum lam^{k-i}`` and ``W2 = sum lam^{2(k-i)}``. Inputs are not modified.
    """
    m = z.shape[0]
    if m == 0:
        return S.copy(), W, W2
    if lam == 1.0:
        return S + z.T @ z, W + m, W2 + m
    w = lam ** np.arange(m - 1, -1, -1, dtype=np.float64)
    decay = lam**m
    return (decay * S + (z * w[:, None]).T @ z, decay * W + float(w.sum()),
            decay * decay * W2 + float((w * w).sum()))


# ----------------------------------------------------------------- blocks
@dataclasses.dataclass
class Blocks:
    """Normalised sample moments needed by the two steps (paper eq. 17-30)."""

    lay: Layout
    Sdp: np.ndarray        # Sigma_{delta_bar phi}     (nb+l) x (na+nb)   eq. (29)
    xi: np.ndarray         # xi_{delta_bar y}          (nb+l)             eq. (29)
    Sphibar: np.ndarray    # Sigma_{phi_bar}           (na+1+nb)^2        eq. (17a)
    Sdd: np.ndarray        # Sigma_{delta_bar}         (nb+l)^2 (standard errors)

    @property
    def Sybar(self) -> np.ndarray:  # Sigma_{phi_bar_y}, (na+1)^2
        k = self.lay.na + 1
        return self.Sphibar[:k, :k]

    @property
    def Syu(self) -> np.ndarray:  # Sigma_{phi_bar_y phi_u}, (na+1) x nb
        k = self.lay.na + 1
        return self.Sphibar[:k, k:]

    @property
    def Su(self) -> np.ndarray:  # Sigma_{phi_u}
        k = self.lay.na + 1
        return self.Sphibar[k:, k:]


def blocks(S: np.ndarray, W: float, lay: Layout) -> Blocks:
    """Normalise the weighted sums and cut out the blocks (eq. 44 and 7)."""
    C = S / W
    d, ph, pb = lay.dbar, lay.phi, lay.phibar
    return Blocks(
        lay=lay,
        Sdp=C[np.ix_(d, ph)],
        xi=-C[d, 0],                     # E[delta_bar y] = -E[delta_bar z_0]
        Sphibar=C[np.ix_(pb, pb)],
        Sdd=C[np.ix_(d, d)],
    )


# ----------------------------------------------------------------- step 1
def sigma_max(bl: Blocks) -> float | None:
    """Largest admissible ``sigma_u`` (Remark 1, eq. 47).

    ``lambda_min`` of ``B_k`` (eq. 21) with zero output noise: the largest
    ``sigma`` with ``Sigma_phi_bar - diag(0, sigma I)`` positive semidefinite
    (Beghelli et al. 1990). ``None`` when ``Sigma_phi_bar_y`` is not positive definite.
    """
    try:
        c = linalg.cho_factor(bl.Sybar, check_finite=False)
    except linalg.LinAlgError:
        return None
    X = linalg.cho_solve(c, bl.Syu, check_finite=False)
    Bm = bl.Su - bl.Syu.T @ X
    val = float(np.linalg.eigvalsh(0.5 * (Bm + Bm.T))[0])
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
    (eq. 64): ``theta = F^-1 f``, ``V = xi^T xi - f^T theta``,
    ``f' = -J_bar^T xi`` (65a), ``F' = -(J_bar^T G + G^T J_bar)`` (65b),
    ``F'' = 2 J_bar^T J_bar`` (68b), and, written with ``theta``,
    ``V' = -2 f'^T theta + theta^T F' theta`` and
    ``V'' = -2 w^T F^-1 w + theta^T F'' theta`` with ``w = f' - F' theta``
    (the same as eq. 66-68 after expanding ``F^-1'`` and ``F^-1''``).
    Returns ``None`` when ``G`` loses column rank.
    """
    G = bl.Sdp - sigma * jbar
    f = G.T @ bl.xi
    F = G.T @ G
    try:
        c = linalg.cho_factor(F, check_finite=False)
    except linalg.LinAlgError:
        return None
    theta = linalg.cho_solve(c, f, check_finite=False)
    if not np.all(np.isfinite(theta)):
        return None
    r = G @ theta - bl.xi
    V = float(r @ r)
    df = -jbar.T @ bl.xi
    JG = jbar.T @ G
    dF = -(JG + JG.T)
    d2F = 2.0 * (jbar.T @ jbar)
    dV = float(-2.0 * df @ theta + theta @ dF @ theta)
    w = df - dF @ theta
    d2V = float(-2.0 * w @ linalg.cho_solve(c, w, check_finite=False) + theta @ d2F @ theta)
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

    best = float(grid[j])
    lo = float(grid[max(j - 1, 0)])
    hi = float(grid[min(j + 1, SIGMA_GRID - 1)])
    d_lo, d_mid, d_hi = dv(lo), dv(best), dv(hi)
    sigma = best
    if j > 0 and math.isfinite(d_lo) and math.isfinite(d_mid) and d_lo < 0.0 <= d_mid:
        sigma = optimize.brentq(dv, lo, best, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    elif j < SIGMA_GRID - 1 and math.isfinite(d_mid) and math.isfinite(d_hi) \
            and d_mid <= 0.0 < d_hi:
        sigma = optimize.brentq(dv, best, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    elif 0 < j < SIGMA_GRID - 1:  # noisy derivative: bounded scalar search on V
        res = optimize.minimize_scalar(
            lambda s: (v_eval(bl, s, jbar) or VEval(math.inf, np.zeros(0), 0, 0)).V,
            bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
        sigma = float(res.x)
    ev = v_eval(bl, sigma, jbar)
    if ev is None:
        return None
    at_bound = sigma <= 0.0 or sigma >= smax
    return Step1(sigma=float(sigma), theta=ev.theta, V=ev.V, smax=smax, at_bound=at_bound)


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
    from one sample to the next).
    """
    lay = bl.lay
    na = lay.na
    abar = np.concatenate([[1.0], theta[:na]])
    H = np.zeros((na, na + 1))
    for j in range(1, na + 1):
        for m in range(na + 1):
            H[j - 1, abs(j - m)] += abar[m]
    k = na + 1
    S = bl.Sphibar
    # rows of phi_y inside phi_bar are 1..na; columns of phi are [1..na, k..]
    cols = np.concatenate([np.arange(1, k), np.arange(k, k + lay.nb)])
    h = S[1:k][:, cols] @ theta + S[1:k, 0]  # xi_{phi_y y} = -E[phi_y z_0] = -S[1:k, 0]
    _, _, vt = np.linalg.svd(H)
    N = vt[-1].copy()
    lead = int(np.argmax(np.abs(N) > 1e-12 * np.abs(N).max())) if N[0] == 0.0 else 0
    if N[lead] < 0:
        N = -N
    rho0 = np.linalg.lstsq(H, h, rcond=None)[0]
    return Affine(H=H, h=h, N=N, rho0=rho0, T1=linalg.toeplitz(N), T0=linalg.toeplitz(rho0))


def schur_y(bl: Blocks) -> np.ndarray | None:
    """Upper bound of eq. (63): ``Sigma_ybar - Sigma_ybar_u Sigma_u^-1 Sigma_u_ybar``."""
    try:
        c = linalg.cho_factor(bl.Su, check_finite=False)
    except linalg.LinAlgError:
        return None
    Sy = bl.Sybar - bl.Syu @ linalg.cho_solve(c, bl.Syu.T, check_finite=False)
    return 0.5 * (Sy + Sy.T)


def varsigma(bl: Blocks, aff: Affine, alpha: float) -> float | None:
    """``varsigma_k(alpha) = lambda_min(B_k(alpha))`` of eq. (41) with eq. (21)."""
    T = aff.T0 + alpha * aff.T1
    try:
        c = linalg.cho_factor(bl.Sybar - T, check_finite=False)
    except linalg.LinAlgError:
        return None
    Bm = bl.Su - bl.Syu.T @ linalg.cho_solve(c, bl.Syu, check_finite=False)
    val = float(np.linalg.eigvalsh(0.5 * (Bm + Bm.T))[0])
    return val if math.isfinite(val) else None


def _is_pd(M: np.ndarray) -> bool:
    try:
        linalg.cho_factor(M, check_finite=False)
    except linalg.LinAlgError:
        return False
    return True


def feasible(aff: Affine, Sy: np.ndarray, alpha: float) -> bool:
    """Eq. (63): ``0 < T(rho(alpha)) < Sy``."""
    T = aff.T0 + alpha * aff.T1
    return _is_pd(T) and _is_pd(Sy - T)


def _interval_from(aff: Affine, Sy: np.ndarray, alpha_f: float) -> tuple[float, float] | None:
    """Exact feasible interval of eq. (63) around a feasible ``alpha_f``.

    ``T(alpha_f + t) = L (I + t M) L^T`` with ``M = L^-1 T1 L^-T``: positive definite
    iff ``1 + t mu > 0`` for every eigenvalue ``mu`` of ``M``; the same for
    ``Sy - T``.
    """
    lo, hi = -math.inf, math.inf
    T = aff.T0 + alpha_f * aff.T1
    for base, sign in ((T, 1.0), (Sy - T, -1.0)):
        try:
            L = linalg.cholesky(base, lower=True, check_finite=False)
        except linalg.LinAlgError:
            return None
        Li = linalg.solve_triangular(L, np.eye(L.shape[0]), lower=True, check_finite=False)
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

    ``min(lambda_min(T), lambda_min(Sy - T))`` is concave in ``alpha`` (``T`` is
    affine in it), so a bounded scalar search finds a feasible point if there is one;
    ``alpha`` is bounded by ``|alpha| <= ||rho|| <= sqrt(na+1) max diag(Sy)``.
    """
    R = math.sqrt(aff.N.size) * float(np.max(np.diag(Sy))) + float(np.abs(aff.rho0).sum())
    if not (math.isfinite(R) and R > 0):
        return None

    def neg_margin(a: float) -> float:
        T = aff.T0 + a * aff.T1
        return -min(float(np.linalg.eigvalsh(T)[0]), float(np.linalg.eigvalsh(Sy - T)[0]))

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
    KtK_inv = np.linalg.inv(Kn.T @ Kn)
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
