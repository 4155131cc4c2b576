"""Frisch-scheme solution set of one covariance matrix: :func:`frisch_set`.

The algebra of ``_frisch_set`` (BBRF eq. 6, 8, 10; Kalman's test, GDS
Theorems 2-3) on a single ``(n, n)`` matrix, with a path on Python floats for
``n <= SMALL_N`` (no numpy call per update) that the numpy path backs up on
ill-conditioned input.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._frisch_set import MIN_PIVOT

__all__ = ["FrischSet", "frisch_set"]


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
