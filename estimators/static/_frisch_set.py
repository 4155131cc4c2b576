"""Frisch-scheme solution set of a covariance matrix, vectorised over a stack.

References
----------
[BBRF] Massaroli, Miyagusuku, Califano, Faragasso, Yamashita, Asama, "A Novel
       Recursive Linear Estimator Based on the Frisch Scheme" (the BBRF paper,
       ``papers/bbrf-bounding-box-recursive-frisch.txt``).
[GDS]  Guidorzi, Diversi, Soverini, "Some Issues on Errors-in-Variables
       Identification", Part I (``papers/frisch-scheme-eiv-guidorzi-diversi-soverini.txt``).

For a positive definite sample covariance ``Sigma`` (n variables) the Frisch
scheme admits every diagonal noise covariance ``D >= 0`` with ``Sigma - D >= 0``
singular [GDS eq. 20-21]. Its n "corner" solutions are the ordinary least
squares (OLS) regressions, one per variable taken as the noisy one:

* the maximal admissible noise variance of variable j is
  ``sigma_j^2 = det Sigma / det Sigma_j`` [BBRF eq. 6, 10]. By the cofactor
  formula for the inverse, ``det Sigma_j / det Sigma = (Sigma^-1)_jj``, so
  ``sigma_j^2 = 1 / (Sigma^-1)_jj``;
* the OLS vertex j spans ``null(Sigma - sigma_j^2 e_j e_j^T)`` [BBRF eq. 10].
  With ``P = Sigma^-1``: ``(Sigma - e_j e_j^T / P_jj) P e_j = e_j - e_j = 0``, so
  the vertex is column j of ``P``, normalised so that the chosen coefficient
  (``normalize``, default the last) equals 1.

So one factorisation of ``Sigma`` gives all n vertices (the paper's literal
formulation needs n determinant ratios and n SVD null spaces, O(n^4); see
:func:`estimators.frisch_reference.reference_vertices`).

The simplex volume [BBRF eq. 8] ``|det [S; 1 ... 1]| / (n-1)!`` also has a
closed form: the n full coefficient vectors ``a_j = P e_j / P_kj`` are the
columns of ``P diag(1/P_kj)`` and, up to a row permutation, of ``[S; 1...1]``;
hence ``det = det P / prod_j P_kj = 1 / (det Sigma prod_j P_kj)``.

Kalman's test [GDS Theorem 2]: ``Maxcor_F(Sigma) = 1`` (and then the simplex of
the n OLS solutions *is* the solution set, [GDS Theorem 3], [BBRF Theorem 1])
when ``Sigma^-1`` is Frobenius-like (entrywise positive) after changing the
sign of some variables, i.e. when there are signs ``s_i`` with
``s_i s_j P_ij > 0`` for every i, j. The signs are forced by the first row
(``s_j = sign P_0j``), so the test is one sign check of ``P``. Equivalently: all
n vertices lie in the same open orthant. ``maxcor_margin`` is
``min_ij s_i s_j P_ij / sqrt(P_ii P_jj)``, the smallest absolute partial
correlation when the test passes, negative when it fails.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

#: A covariance is accepted as positive definite when every Cholesky pivot
#: ``L_ii^2 / Sigma_ii`` (1 - R^2 of variable i regressed on the previous ones)
#: exceeds this; exactly singular matrices otherwise pass on rounding error.
MIN_PIVOT = 1e-13

__all__ = [
    "FrischSet",
    "SolutionSets",
    "box_volume",
    "frisch_set",
    "kalman_test",
    "solution_sets",
    "window_boxes",
]


@dataclasses.dataclass
class SolutionSets:
    """Frisch solution sets of a stack of K covariance matrices (n variables).

    Every array has the stack dimension first. Entries of a matrix that is
    not positive definite (``ok`` false) are zeros / false and must be ignored.

    ``vertices[k, j]`` is OLS vertex j of matrix k: the n-1 free coefficients
    (the ``normalize`` one, fixed to 1, removed). ``lower``/``upper`` are the
    simplex bounds l, u [BBRF Definition 3], ``box_volume`` the volume of the
    simplex bounding box [BBRF Definition 4], ``simplex_volume`` eq. 8.
    """

    ok: np.ndarray               # (K,) bool: positive definite, finite
    bounded: np.ndarray          # (K,) bool: every vertex finite (ok and P_kj != 0)
    vertices: np.ndarray         # (K, n, n-1)
    lower: np.ndarray            # (K, n-1)
    upper: np.ndarray            # (K, n-1)
    max_noise: np.ndarray        # (K, n) maximal admissible noise variances (eq. 6)
    log_simplex_volume: np.ndarray  # (K,) natural log of eq. 8 (-inf when degenerate)
    maxcor_one: np.ndarray       # (K,) bool, Kalman's test
    maxcor_margin: np.ndarray    # (K,) float in [-1, 1]

    @property
    def simplex_volume(self) -> np.ndarray:
        with np.errstate(over="ignore", under="ignore"):
            return np.exp(self.log_simplex_volume)

    @property
    def box_volume(self) -> np.ndarray:
        return box_volume(self.lower, self.upper)


def free_indices(n: int, normalize: int) -> np.ndarray:
    """Indices of the n-1 coefficients left free when ``normalize`` is fixed to 1."""
    return np.array([i for i in range(n) if i != normalize], dtype=np.intp)


#: Boxes with up to this many coordinates get their volume on Python floats: the
#: ``errstate`` and ``prod`` calls cost ~12 µs, most of a small estimate.
SMALL_BOX = 16


def box_volume(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Volume of the axis-aligned box ``prod_i [lower_i, upper_i]`` [BBRF eq. 15].

    Eq. 15 writes ``prod |mu_i - gamma_i|``; the absolute value would give an
    empty intersection (some ``gamma_i > mu_i``) a positive volume, so here an
    empty box has volume 0 (its Lebesgue measure), which keeps Theorem 3's
    monotonicity true.
    """
    lower, upper = np.asarray(lower), np.asarray(upper)
    if lower.ndim == 1 and lower.shape[0] <= SMALL_BOX:
        vol = 1.0                          # one box: a left-to-right product, like np.prod
        for lo, hi in zip(lower.tolist(), upper.tolist(), strict=True):
            vol *= max(hi - lo, 0.0)       # a NaN width stays NaN, as in np.maximum
        return np.float64(vol)
    width = np.maximum(upper - lower, 0.0)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        return np.prod(width, axis=-1)


def kalman_test(precision: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kalman's Frobenius-like test of ``Sigma^-1`` [GDS Theorem 2].

    ``precision`` is a stack (..., n, n) of inverse covariance matrices.
    Returns ``(maxcor_one, margin)``: the test result and
    ``min_ij s_i s_j P_ij / sqrt(P_ii P_jj)`` with ``s_j = sign(P_0j)``.
    """
    p = np.asarray(precision, dtype=np.float64)
    s = np.sign(p[..., 0, :])
    signed = p * s[..., :, None] * s[..., None, :]
    d = np.sqrt(np.abs(np.diagonal(p, axis1=-2, axis2=-1)))
    with np.errstate(divide="ignore", invalid="ignore"):
        normed = signed / (d[..., :, None] * d[..., None, :])
    margin = np.min(normed, axis=(-2, -1))
    margin = np.where(np.isfinite(margin), margin, -1.0)
    return margin > 0.0, margin


def _positive_definite(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cholesky factors of a stack and which matrices are positive definite.

    One stacked call in the usual case; a per-matrix pass only when some
    matrix of the stack is not positive definite (or not finite). Matrices
    that fail are replaced by the identity in the returned ``work`` stack so
    that later stacked calls cannot raise.
    """
    k, n, _ = cov.shape
    if np.isfinite(cov).all():
        try:
            chol = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            pass
        else:
            ok = _pivots_ok(chol, cov)
            return ok, (chol if ok.all() else np.where(ok[:, None, None], chol, np.eye(n)))
    ok = np.isfinite(cov).all(axis=(1, 2))
    chol = np.empty_like(cov)
    eye = np.eye(n)
    for i in range(k):
        try:
            chol[i] = np.linalg.cholesky(cov[i]) if ok[i] else eye
        except np.linalg.LinAlgError:
            ok[i] = False
            chol[i] = eye
    ok &= _pivots_ok(chol, np.where(ok[:, None, None], cov, eye))
    return ok, np.where(ok[:, None, None], chol, eye)


def _pivots_ok(chol: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Rank guard on a stack of Cholesky factors (see :data:`MIN_PIVOT`)."""
    piv = np.diagonal(chol, axis1=-2, axis2=-1) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = piv / np.diagonal(cov, axis1=-2, axis2=-1)
    return (rel > MIN_PIVOT).all(axis=-1)


def window_boxes(cov: np.ndarray, normalize: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Simplex bounding boxes of a stack (K, n, n): the lean path for BBRF windows.

    Returns ``(usable, maxcor_one, lower, upper)``: ``usable`` = positive
    definite with every OLS vertex finite; ``lower``/``upper`` (K, n-1) are
    the simplex bounds l, u [BBRF Definition 3] of the vertices
    ``P e_j / P_kj`` [BBRF eq. 6, 10]. Kalman's test [GDS Theorem 2] is
    evaluated as "all vertices in one open orthant": ``s_i s_j P_ij > 0`` for
    some signs s holds exactly when every P_jk is nonzero and, for each
    coordinate i, ``P_ji / P_jk`` has the same nonzero sign for all j
    (take ``s_i`` = that sign; ``P_jj > 0`` forces ``sign P_jk = s_j``), i.e.
    when no free coordinate of the box straddles 0.
    """
    cov = np.asarray(cov, dtype=np.float64)
    k, n, _ = cov.shape
    ok, _ = _positive_definite(cov)
    work = cov if ok.all() else np.where(ok[:, None, None], cov, np.eye(n))
    p = np.linalg.inv(work)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        v = p / p[:, :, normalize, None]               # row j of P (= column j) / P_jk
    lower = np.delete(v.min(axis=1), normalize, axis=1)
    upper = np.delete(v.max(axis=1), normalize, axis=1)
    usable = ok & np.isfinite(lower).all(axis=1) & np.isfinite(upper).all(axis=1)
    maxcor = usable & ((lower > 0.0) | (upper < 0.0)).all(axis=1)
    return usable, maxcor, lower, upper


def solution_sets(cov: np.ndarray, normalize: int) -> SolutionSets:
    """Frisch solution sets of a stack (K, n, n) of covariance matrices.

    One Cholesky factorisation and one inverse per matrix, all matrices in
    the same numpy calls (see the module docstring for the algebra).
    """
    cov = np.asarray(cov, dtype=np.float64)
    if cov.ndim != 3 or cov.shape[1] != cov.shape[2]:
        raise ValueError(f"need a (K, n, n) stack, got shape {cov.shape}")
    k, n, _ = cov.shape
    if not 0 <= normalize < n:
        raise ValueError(f"normalize must be in [0, {n}), got {normalize}")
    free = free_indices(n, normalize)
    ok, chol = _positive_definite(cov)
    p = np.linalg.inv(np.where(ok[:, None, None], cov, np.eye(n)))
    # Symmetrise so that rounding in the two triangles cannot disagree in sign.
    p = 0.5 * (p + np.swapaxes(p, 1, 2))
    diag_p = np.diagonal(p, axis1=1, axis2=2)
    ok &= np.isfinite(p).all(axis=(1, 2)) & (diag_p > 0).all(axis=1)

    pivot = p[:, :, normalize]                        # P_jk for every vertex j
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        vertices = p[:, :, free] / pivot[:, :, None]  # row j of P = column j (symmetric)
        max_noise = 1.0 / diag_p
        logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
        log_vol = -math.lgamma(n) - logdet - np.sum(np.log(np.abs(pivot)), axis=1)
    bounded = ok & np.isfinite(vertices).all(axis=(1, 2)) & np.isfinite(log_vol)
    vertices = np.where(bounded[:, None, None], vertices, 0.0)
    lower = vertices.min(axis=1)
    upper = vertices.max(axis=1)
    maxcor, margin = kalman_test(p)
    maxcor &= ok
    margin = np.where(ok, margin, -1.0)
    return SolutionSets(
        ok=ok,
        bounded=bounded,
        vertices=vertices,
        lower=lower,
        upper=upper,
        max_noise=np.where(ok[:, None], max_noise, 0.0),
        log_simplex_volume=np.where(bounded, log_vol, -np.inf),
        maxcor_one=maxcor,
        maxcor_margin=margin,
    )


@dataclasses.dataclass
class FrischSet:
    """Frisch solution set of one covariance matrix (see :func:`solution_sets`)."""

    ok: bool
    bounded: bool
    vertices: np.ndarray         # (n, n-1)
    lower: np.ndarray            # (n-1,)
    upper: np.ndarray            # (n-1,)
    max_noise: np.ndarray        # (n,)
    simplex_volume: float        # eq. 8
    box_volume: float            # eq. 15 applied to the simplex bounds
    maxcor_one: bool
    maxcor_margin: float


#: Up to this many variables :func:`frisch_set` runs on Python floats (no numpy calls).
SMALL_N = 4
#: The Python-float path is only taken for well-conditioned matrices: every
#: Cholesky pivot ``L_ii^2 / Sigma_ii`` and every partial correlation
#: ``|P_ij| / sqrt(P_ii P_jj)`` at least this. It rounds differently from LAPACK;
#: these bounds keep it within ~1e-11 (relative) of the numpy path, which then
#: handles the ill-conditioned rest exactly as before.
SMALL_MIN_COND = 1e-3


def _small_set(c: list[list[float]], n: int, normalize: int) -> FrischSet | None:
    """:func:`frisch_set` on Python floats for ``n <= SMALL_N``; None -> use numpy.

    The same algebra: the Cholesky factor ``L`` of ``Sigma`` (lower triangle),
    ``P = Sigma^-1 = L^-T L^-1`` (symmetric by construction), vertices
    ``P e_j / P_kj`` [BBRF eq. 6, 10], eq. 8 in closed form, Kalman's sign test
    [GDS Theorem 2]. Anything unusual (a matrix that is not positive definite
    or ill-conditioned, see :data:`SMALL_MIN_COND`, a tiny ``P_ij``, overflow)
    is left to the numpy path so that those cases behave exactly as there.
    """
    sqrt, isfinite = math.sqrt, math.isfinite
    for row in c:
        for v in row:
            if not isfinite(v):
                return None
    if n == 3:
        chol_diag, p = _inverse3(c)
    else:
        chol_diag, p = _inverse_small(c, n)
    if p is None:
        return None
    diag_p = [p[i][i] for i in range(n)]
    d = []
    for v in diag_p:
        if not (isfinite(v) and v > 0.0):
            return None
        d.append(sqrt(v))
    s = [1.0 if v > 0 else (-1.0 if v < 0 else 0.0) for v in p[0]]
    margin = math.inf
    for i in range(n):
        pi, si, di = p[i], s[i], d[i]
        for j in range(n):
            dd = di * d[j]
            if not abs(pi[j]) >= SMALL_MIN_COND * dd:     # also rejects inf, nan
                return None
            v = pi[j] * (si * s[j]) / dd
            if v < margin:
                margin = v
    free = [i for i in range(n) if i != normalize]
    vertices = []
    log_piv = 0.0
    for j in range(n):
        pj = p[j]
        pv = pj[normalize]
        vertices.append([pj[i] / pv for i in free])
        log_piv += math.log(abs(pv))
    log_det = 0.0
    for v in chol_diag:
        log_det += math.log(v)
    log_vol = -math.lgamma(n) - 2.0 * log_det - log_piv
    if not log_vol < 700.0:
        return None
    vol = math.exp(log_vol)
    lower, upper = list(vertices[0]), list(vertices[0])
    for row in vertices[1:]:
        for i, v in enumerate(row):
            if v < lower[i]:
                lower[i] = v
            elif v > upper[i]:
                upper[i] = v
    box = 1.0
    for lo, hi in zip(lower, upper, strict=True):
        box *= max(hi - lo, 0.0)
    return FrischSet(ok=True, bounded=True, vertices=np.array(vertices), lower=np.array(lower),
                     upper=np.array(upper), max_noise=np.array([1.0 / v for v in diag_p]),
                     simplex_volume=vol, box_volume=box, maxcor_one=margin > 0.0,
                     maxcor_margin=margin)


def _inverse_small(c: list[list[float]], n: int
                   ) -> tuple[list[float], list[list[float]] | None]:
    """Cholesky diagonal of ``Sigma`` and ``P = L^-T L^-1`` (None: not well conditioned)."""
    sqrt = math.sqrt
    chol = [[0.0] * n for _ in range(n)]
    for i in range(n):
        ci, li = c[i], chol[i]
        for j in range(i):
            lj = chol[j]
            acc = ci[j]
            for t in range(j):
                acc -= li[t] * lj[t]
            li[j] = acc / lj[j]
        acc = ci[i]
        for t in range(i):
            acc -= li[t] * li[t]
        if not (acc >= SMALL_MIN_COND * ci[i] and acc > 0.0):    # implies MIN_PIVOT
            return [], None
        li[i] = sqrt(acc)
    inv_l = [[0.0] * n for _ in range(n)]                    # L^-1, lower triangular
    for j in range(n):
        inv_l[j][j] = 1.0 / chol[j][j]
        for i in range(j + 1, n):
            li = chol[i]
            acc = 0.0
            for t in range(j, i):
                acc -= li[t] * inv_l[t][j]
            inv_l[i][j] = acc / li[i]
    p = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            acc = 0.0
            for t in range(i, n):
                acc += inv_l[t][i] * inv_l[t][j]
            p[i][j] = p[j][i] = acc
    return [chol[i][i] for i in range(n)], p


def _inverse3(c: list[list[float]]) -> tuple[list[float], list[list[float]] | None]:
    """:func:`_inverse_small` written out for n = 3 (same operations, no loops)."""
    sqrt, tol = math.sqrt, SMALL_MIN_COND
    c00, c10, c11, c20, c21, c22 = c[0][0], c[1][0], c[1][1], c[2][0], c[2][1], c[2][2]
    if not (c00 >= tol * c00 and c00 > 0.0):
        return [], None
    l00 = sqrt(c00)
    l10 = c10 / l00
    acc = c11 - l10 * l10
    if not (acc >= tol * c11 and acc > 0.0):
        return [], None
    l11 = sqrt(acc)
    l20 = c20 / l00
    l21 = (c21 - l20 * l10) / l11
    acc = c22 - l20 * l20 - l21 * l21
    if not (acc >= tol * c22 and acc > 0.0):
        return [], None
    l22 = sqrt(acc)
    m00, m11, m22 = 1.0 / l00, 1.0 / l11, 1.0 / l22
    m10 = (0.0 - l10 * m00) / l11
    m20 = (0.0 - l20 * m00 - l21 * m10) / l22
    m21 = (0.0 - l21 * m11) / l22
    p10 = m10 * m11 + m20 * m21
    p20 = m20 * m22
    p21 = m21 * m22
    return [l00, l11, l22], [[m00 * m00 + m10 * m10 + m20 * m20, p10, p20],
                             [p10, m11 * m11 + m21 * m21, p21],
                             [p20, p21, m22 * m22]]


def frisch_set(cov: np.ndarray, normalize: int) -> FrischSet:
    """Frisch solution set of one (n, n) covariance matrix (same algebra, 2-D calls)."""
    cov = np.asarray(cov, dtype=np.float64)
    n = cov.shape[0]
    if cov.shape != (n, n) or not 0 <= normalize < n:
        raise ValueError(f"need an (n, n) matrix and 0 <= normalize < n, got {cov.shape}")
    if n <= SMALL_N:
        fast = _small_set(cov.tolist(), n, normalize)
        if fast is not None:
            return fast
    nothing = FrischSet(ok=False, bounded=False, vertices=np.zeros((n, n - 1)),
                        lower=np.zeros(n - 1), upper=np.zeros(n - 1), max_noise=np.zeros(n),
                        simplex_volume=0.0, box_volume=0.0, maxcor_one=False,
                        maxcor_margin=-1.0)
    if not np.isfinite(cov).all():           # cholesky does not raise on NaN
        return nothing
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return nothing
    diag_l = np.diagonal(chol)
    diag_c = np.diagonal(cov)
    with np.errstate(all="ignore"):
        if not (diag_l * diag_l > MIN_PIVOT * diag_c).all():
            return nothing
        p = np.linalg.inv(cov)
        p = 0.5 * (p + p.T)
        diag_p = np.diagonal(p)
        if not (np.isfinite(p).all() and (diag_p > 0).all()):
            return nothing
        pivot = p[:, normalize]
        vertices = np.delete(p, normalize, axis=1) / pivot[:, None]
        log_vol = float(-math.lgamma(n) - 2.0 * np.log(diag_l).sum()
                        - np.log(np.abs(pivot)).sum())
        vol = math.exp(log_vol) if log_vol < 700.0 else math.inf
        s = np.sign(p[0])
        d = np.sqrt(diag_p)
        margin = float((p * np.outer(s, s) / np.outer(d, d)).min())
        bounded = bool(np.isfinite(vertices).all()) and math.isfinite(vol)
        if not bounded:
            vertices = np.zeros((n, n - 1))
            vol = 0.0
        lower, upper = vertices.min(axis=0), vertices.max(axis=0)
        box = float(np.prod(np.maximum(upper - lower, 0.0)))
    if not math.isfinite(margin):
        margin = -1.0
    return FrischSet(ok=True, bounded=bounded, vertices=vertices, lower=lower, upper=upper,
                     max_noise=1.0 / diag_p, simplex_volume=vol, box_volume=box,
                     maxcor_one=margin > 0.0, maxcor_margin=margin)
