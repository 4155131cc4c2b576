"""Frisch-scheme solution set of a covariance matrix, vectorised over a stack.

(:func:`frisch_set`, the same algebra for one matrix, is in ``_single_set``.)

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
:func:`frisch.estimators.static.reference_vertices`).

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

from ._closed_form import SIZES as CLOSED_SIZES
from ._closed_form import window_boxes_closed

#: A covariance is accepted as positive definite when every Cholesky pivot
#: ``L_ii^2 / Sigma_ii`` (1 - R^2 of variable i regressed on the previous ones)
#: exceeds this; exactly singular matrices otherwise pass on rounding error.
MIN_PIVOT = 1e-13

__all__ = [
    "SolutionSets",
    "box_volume",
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

    For n <= 3 the cofactors give all of it in closed form, one elementwise
    call per entry over the stack (:mod:`._closed_form`; 15-25x for 20 000
    windows in ``frisch bench``);
    larger n take :func:`window_boxes_lapack`.
    """
    cov = np.asarray(cov, dtype=np.float64)
    if cov.shape[1] in CLOSED_SIZES:
        return window_boxes_closed(cov, normalize, MIN_PIVOT)
    return window_boxes_lapack(cov, normalize)


def window_boxes_lapack(cov: np.ndarray, normalize: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`window_boxes` of any n: a stacked Cholesky factor (the rank guard), then
    ``P = Sigma^-1`` by LAPACK, one matrix at a time inside numpy's stacked loops."""
    cov = np.asarray(cov, dtype=np.float64)
    n = cov.shape[1]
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
