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
from scipy import optimize

# ----------------------------------------------------- small-matrix helpers
# The recursive kind works on 1x1 .. 3x3 blocks once per sample, where numpy's
# LAPACK wrappers cost ~10 us a call; closed forms for n <= 2 keep the per-sample
# work small. Results equal the LAPACK ones to rounding.


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A^-1 b`` for a small square ``A`` (raises ``LinAlgError`` if singular)."""
    n = A.shape[0]
    if n == 1:
        if A[0, 0] == 0.0:
            raise np.linalg.LinAlgError("singular")
        return b / A[0, 0]
    if n == 2:
        (a, c), (d, e) = A.tolist()
        det = a * e - c * d
        if det == 0.0:
            raise np.linalg.LinAlgError("singular")
        if b.ndim == 1:
            b0, b1 = b.tolist()
            return np.array([(e * b0 - c * b1) / det, (a * b1 - d * b0) / det])
        return (np.array([[e, -c], [-d, a]]) / det) @ b
    return np.linalg.solve(A, b)


def _inv(A: np.ndarray) -> np.ndarray:
    """``A^-1`` for a small square ``A`` (raises ``LinAlgError`` if singular)."""
    if A.shape[0] == 2:
        (a, c), (d, e) = A.tolist()
        det = a * e - c * d
        if det == 0.0:
            raise np.linalg.LinAlgError("singular")
        return np.array([[e / det, -c / det], [-d / det, a / det]])
    return _solve(A, np.eye(A.shape[0]))


def _lmin(A: np.ndarray) -> float:
    """Smallest eigenvalue of the symmetric part of a small ``A``."""
    n = A.shape[0]
    if n == 1:
        return float(A[0, 0])
    if n == 2:
        (a, b), (c, d) = A.tolist()
        return 0.5 * (a + d) - math.hypot(0.5 * (a - d), 0.5 * (b + c))
    return float(np.linalg.eigvalsh(0.5 * (A + A.T))[0])


def _lmax(A: np.ndarray) -> float:
    return -_lmin(-A)


def _is_pd(M: np.ndarray) -> bool:
    """Positive definiteness of a small symmetric ``M`` (Sylvester / Cholesky)."""
    n = M.shape[0]
    if n == 1:
        return bool(M[0, 0] > 0.0)
    if n == 2:
        (a, b), (c, d) = M.tolist()
        return a > 0.0 and a * d - b * c > 0.0
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return False
    return True


def _chol(M: np.ndarray) -> np.ndarray | None:
    """Lower Cholesky factor of a small symmetric ``M``, ``None`` if not PD."""
    n = M.shape[0]
    if n == 1:
        return np.sqrt(M) if M[0, 0] > 0.0 else None
    if n == 2:
        if not _is_pd(M):
            return None
        l11 = math.sqrt(M[0, 0])
        l21 = M[1, 0] / l11
        return np.array([[l11, 0.0], [l21, math.sqrt(max(M[1, 1] - l21 * l21, 0.0))]])
    try:
        return np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return None


def well_conditioned(A: np.ndarray, limit: float) -> bool:
    """``cond(A) <= limit`` without dividing by a zero singular value."""
    if not np.all(np.isfinite(A)):
        return False
    sv = np.linalg.svd(A, compute_uv=False)
    return bool(sv[-1] > 0.0 and sv[0] <= limit * sv[-1])


MAX_ABS = 1e100  # rows beyond this would overflow the second moments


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

    def __post_init__(self) -> None:
        na, nb, l = self.na, self.nb, self.l  # noqa: E741
        n = na + 1 + nb + l
        put = object.__setattr__
        put(self, "n", n)
        put(self, "history", max(na, nb + l))     # past rows before the first full z
        put(self, "n_theta", na + nb)
        put(self, "ybar", np.arange(0, na + 1))    # phi_bar_y = [-y_i .. -y_{i-na}]
        put(self, "phi_y", np.arange(1, na + 1))
        put(self, "phi_u", np.arange(na + 1, na + 1 + nb))
        put(self, "dbar", np.arange(na + 1, n))    # delta_bar: input lags 1 .. nb + l
        put(self, "phi", np.concatenate([self.phi_y, self.phi_u]))
        put(self, "phibar", np.concatenate([self.ybar, self.phi_u]))
        put(self, "ix_dphi", np.ix_(self.dbar, self.phi))
        put(self, "ix_pbar", np.ix_(self.phibar, self.phibar))
        put(self, "ix_dd", np.ix_(self.dbar, self.dbar))
        k = na + 1
        put(self, "toe", np.abs(np.arange(k)[:, None] - np.arange(k)[None, :]))
        H_idx = np.zeros((na, k, k))  # H[j-1, tau] = sum_m abar_m [|j - m| == tau]
        for j in range(1, na + 1):
            for m in range(k):
                H_idx[j - 1, abs(j - m), m] = 1.0
        put(self, "H_idx", H_idx)

    n: int = dataclasses.field(init=False, repr=False, compare=False)
    history: int = dataclasses.field(init=False, repr=False, compare=False)
    n_theta: int = dataclasses.field(init=False, repr=False, compare=False)
    ybar: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    phi_y: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    phi_u: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    dbar: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    phi: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    phibar: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    ix_dphi: tuple = dataclasses.field(init=False, repr=False, compare=False)
    ix_pbar: tuple = dataclasses.field(init=False, repr=False, compare=False)
    ix_dd: tuple = dataclasses.field(init=False, repr=False, compare=False)
    toe: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    H_idx: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)

    def toeplitz(self, rho: np.ndarray) -> np.ndarray:
        """Symmetric Toeplitz matrix of ``rho`` (eq. 18, size ``na + 1``)."""
        return rho[self.toe]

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
    C: np.ndarray          # Sigma_z = S / W
    Sdp: np.ndarray        # Sigma_{delta_bar phi}     (nb+l) x (na+nb)   eq. (29)
    xi: np.ndarray         # xi_{delta_bar y}          (nb+l)             eq. (29)
    Sphibar: np.ndarray    # Sigma_{phi_bar}           (na+1+nb)^2        eq. (17a)
    Sybar: np.ndarray      # Sigma_{phi_bar_y}         (na+1)^2
    Syu: np.ndarray        # Sigma_{phi_bar_y phi_u}   (na+1) x nb
    Su: np.ndarray         # Sigma_{phi_u}             nb^2

    @property
    def Sdd(self) -> np.ndarray:  # Sigma_{delta_bar}, (nb+l)^2 (standard errors)
        return self.C[self.lay.ix_dd]


def blocks(S: np.ndarray, W: float, lay: Layout) -> Blocks:
    """Normalise the weighted sums and cut out the blocks (eq. 44 and 7)."""
    C = S / W
    Sp = C[lay.ix_pbar]
    k = lay.na + 1
    return Blocks(lay=lay, C=C, Sdp=C[lay.ix_dphi], xi=-C[lay.dbar, 0], Sphibar=Sp,
                  Sybar=Sp[:k, :k], Syu=Sp[:k, k:], Su=Sp[k:, k:])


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
