"""Simplex boxes of 2x2 and 3x3 window covariances in closed form [BBRF eq. 6, 10].

[BBRF] Massaroli et al., "A Novel Recursive Linear Estimator Based on the
       Frisch Scheme" (``papers/bbrf-bounding-box-recursive-frisch.txt``).

:func:`frisch.estimators.static.window_boxes` factorises every window
covariance with LAPACK (a Cholesky factor for the rank guard, then an
inverse): one library call per matrix inside numpy's stacked loops, 1-2 µs
a 3x3 window. For n <= 3 the same quantities have short closed forms
that are one elementwise numpy call per entry over the whole stack:

* the vertices [BBRF eq. 6, 10] are the columns of ``P = Sigma^-1`` scaled so
  that coefficient k is 1: ``P_ji / P_jk``. With ``P = adj(Sigma) / det Sigma``
  the determinant cancels, so the vertex is ``C_ji / C_jk`` on the cofactors
  ``C`` of ``Sigma`` (symmetric, like ``Sigma``);
* positive definiteness is Sylvester's criterion on the leading minors
  ``D_1 = Sigma_00``, ``D_2``, ``D_3 = det Sigma``, and the Cholesky pivots
  of the rank guard (:data:`frisch.estimators.static.MIN_PIVOT`) are
  ``L_ii^2 = D_i / D_(i-1)``, so ``L_ii^2 / Sigma_ii`` needs no factor;
* every one of these is homogeneous of degree 0 in ``Sigma``, so each window
  is first scaled by the power of two that puts its largest variance in
  [0.5, 1): exact, the same bits, and products of entries cannot overflow
  for rows up to ``max_abs`` = 1e150 (a 3x3 cofactor is a product of two
  entries, up to 1e600 unscaled).

The result agrees with the LAPACK path (``_frisch_set.window_boxes_lapack``) to
rounding: measured against the exact rational answer on random windows,
both are within ~1e-13 relative, the closed form no further than LAPACK
(``tests/estimators/test_closed_form.py``). ``frisch bench`` times the two
in the same run.
"""

from __future__ import annotations

import numpy as np

SIZES = (2, 3)      # the n this module solves; window_boxes uses LAPACK for the others
CHUNK = 8192        # windows per pass: temporaries of 64 kB, below glibc's mmap threshold


def window_boxes_closed(cov: np.ndarray, normalize: int, min_pivot: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``window_boxes`` of a (K, n, n) stack with n in :data:`SIZES`.

    Returns ``(usable, maxcor_one, lower, upper)`` exactly as
    :func:`frisch.estimators.static.window_boxes` defines them. The bounds of
    a window that is not usable are not defined (callers mask them out).
    A stack of more than ``CHUNK`` windows is taken ``CHUNK`` at a time: each
    entry is a temporary of ``8 K`` bytes, and above glibc's mmap threshold
    (128 kB until the first large free) every temporary is fresh pages,
    measured 3-8x slower than the arithmetic itself.
    """
    k, n, _ = cov.shape
    if k <= CHUNK:
        return _boxes(cov, normalize, min_pivot)
    usable = np.empty(k, dtype=bool)
    maxcor = np.empty(k, dtype=bool)
    lower = np.empty((k, n - 1))
    upper = np.empty((k, n - 1))
    for start in range(0, k, CHUNK):
        end = start + CHUNK
        usable[start:end], maxcor[start:end], lower[start:end], upper[start:end] = _boxes(
            cov[start:end], normalize, min_pivot)
    return usable, maxcor, lower, upper


def _boxes(cov: np.ndarray, normalize: int, min_pivot: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`window_boxes_closed` of one chunk."""
    k, n, _ = cov.shape
    flat = cov.reshape(k, n * n)         # entry (i, j) of a window is column n*i + j
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        # each window scaled by the power of two that brings its largest variance into
        # [0.5, 1): exact (no rounding), and every quantity below is homogeneous of degree
        # 0, so the bits are those of the unscaled window, but products of entries up to
        # MAX_ABS**2 cannot overflow (nor tiny ones underflow)
        top = flat[:, 0]
        for d in range(1, n):
            top = np.maximum(top, flat[:, d * (n + 1)])
        # a new (n*n, K) array, one row per entry; never a view of ``cov``
        c = np.multiply(flat.T, np.ldexp(1.0, -np.frexp(top)[1]), order="C")
        if n == 2:
            s00, s01, s11 = c[0], c[1], c[3]
            cof = ((s11, -s01), (-s01, s00))
            d2 = s00 * s11 - s01 * s01
            ok = (s00 > 0.0) & (d2 > 0.0) & (d2 / (s00 * s11) > min_pivot)
        else:
            s00, s01, s02, s11, s12, s22 = c[0], c[1], c[2], c[4], c[5], c[8]
            c00 = s11 * s22 - s12 * s12
            c01 = s02 * s12 - s01 * s22
            c02 = s01 * s12 - s02 * s11
            c11 = s00 * s22 - s02 * s02
            c12 = s01 * s02 - s00 * s12
            d2 = s00 * s11 - s01 * s01                       # = C_22
            d3 = s00 * c00 + s01 * c01 + s02 * c02           # det Sigma
            cof = ((c00, c01, c02), (c01, c11, c12), (c02, c12, d2))
            ok = ((s00 > 0.0) & (d2 > 0.0) & (d3 > 0.0) & (d2 / (s00 * s11) > min_pivot)
                  & (d3 / (d2 * s22) > min_pivot))
        ok &= np.isfinite(c.sum(axis=0))     # one NaN or infinity anywhere: not usable
        usable = ok
        maxcor = np.ones(k, dtype=bool)
        lows, highs = [], []
        for i in range(n):
            if i == normalize:
                continue
            v = [cof[j][i] / cof[j][normalize] for j in range(n)]    # vertex j, coefficient i
            lo, hi = v[0], v[0]
            for vj in v[1:]:
                lo = np.minimum(lo, vj)
                hi = np.maximum(hi, vj)
            usable = usable & np.isfinite(lo) & np.isfinite(hi)
            # Kalman's test: no free coordinate of the box straddles 0 (window_boxes)
            orthant = (lo > 0.0) | (hi < 0.0)
            maxcor &= orthant
            lows.append(lo)
            highs.append(hi)
    # (per coordinate 1-D arrays: a reduction over a (K, n-1) axis of length 2 costs more
    # than all the arithmetic above)
    return usable, usable & maxcor, np.stack(lows, axis=1), np.stack(highs, axis=1)
