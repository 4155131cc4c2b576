"""Closed-form window boxes for n <= 3 (estimators/static/_closed_form.py) against LAPACK.

``window_boxes`` takes the cofactor formulas for 2x2 and 3x3 window
covariances and LAPACK (``window_boxes_lapack``) for the rest. Both must
give the same flags on every window, the same bounds to rounding, and where
they differ by more than that, the closed form must be about as close to the
exact answer as LAPACK: within a factor 2 of LAPACK's distance. Which of the two
is closer on such a window is rounding, and LAPACK's rounding depends on the
BLAS kernel: on window 78 (n = 3, normalised on variable 1) OpenBLAS's Haswell
kernels miss the exact bound by 3.8e-9 and its AVX-512 kernels by 1.96e-9,
while the closed form, which does not call BLAS, misses it by 2.11e-9 on both.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from frisch.estimators.static import window_boxes
from frisch.estimators.static._closed_form import CHUNK, window_boxes_closed
from frisch.estimators.static._frisch_set import MIN_PIVOT, window_boxes_lapack


def _windows(rng: np.random.Generator, k: int, n: int, m: int = 20,
             mixing: bool = True) -> np.ndarray:
    w = rng.standard_normal((k, m, n))
    if mixing:                               # correlated variables: Maxcor = 1 and not
        w = w @ (np.eye(n) + np.triu(rng.uniform(-1, 1, (n, n)), 1))
    return np.matmul(np.swapaxes(w, 1, 2), w) / m


def _degenerate(n: int) -> np.ndarray:
    """Windows every rank guard must refuse, and two it must accept."""
    rng = np.random.default_rng(5)
    good = _windows(rng, 2, n)
    x = rng.standard_normal((20, n))
    dup = x.copy()
    dup[:, -1] = dup[:, 0]                   # an exactly repeated variable: singular
    scaled = x.copy()
    scaled[:, -1] = 3.0 * scaled[:, 0]       # singular up to rounding (pivot ~ 1e-16)
    const = x.copy()
    const[:, 0] = 0.0                        # a variable that is always 0
    near = x.copy()
    near[:, -1] = near[:, 0] + 1e-9 * rng.standard_normal(20)   # pivot ~1e-18 < MIN_PIVOT
    covs = [c.T @ c / 20 for c in (dup, scaled, const, near)]
    nan = good[0].copy()
    nan[0, 1] = nan[1, 0] = np.nan
    inf = good[0].copy()
    inf[n - 1, n - 1] = np.inf
    return np.stack([*covs, np.zeros((n, n)), -np.eye(n), nan, inf, np.diag([1.0] * (n - 1)
                                                                             + [-1e-3]),
                     *good])


def _exact_bounds(cov: np.ndarray, normalize: int) -> tuple[list[float], list[float]]:
    """The box of one 2x2 or 3x3 window in rational arithmetic, rounded once at the end."""
    n = cov.shape[0]
    s = [[Fraction(float(v)) for v in row] for row in cov]

    def cof(i: int, j: int) -> Fraction:
        r = [a for a in range(n) if a != i]
        c = [b for b in range(n) if b != j]
        if n == 2:
            return (-1) ** (i + j) * s[r[0]][c[0]]
        return (-1) ** (i + j) * (s[r[0]][c[0]] * s[r[1]][c[1]] - s[r[0]][c[1]] * s[r[1]][c[0]])

    free = [i for i in range(n) if i != normalize]
    v = [[cof(j, i) / cof(j, normalize) for i in free] for j in range(n)]
    return ([float(min(v[j][c] for j in range(n))) for c in range(n - 1)],
            [float(max(v[j][c] for j in range(n))) for c in range(n - 1)])


@pytest.mark.parametrize("n", [2, 3])
def test_closed_form_matches_lapack_on_every_window(n):
    rng = np.random.default_rng(11 + n)
    covs = np.concatenate([_windows(rng, 3000, n), _windows(rng, 3000, n, mixing=False),
                           _degenerate(n)])
    for normalize in range(n):
        usable, maxcor, lo, hi = window_boxes(covs, normalize)
        ref_usable, ref_maxcor, ref_lo, ref_hi = window_boxes_lapack(covs, normalize)
        assert np.array_equal(usable, ref_usable)
        assert np.array_equal(maxcor, ref_maxcor)
        assert 0 < usable.sum() < len(covs)
        if n == 2:                           # a 2x2 inverse is always Frobenius-like
            assert np.array_equal(maxcor, usable)
        else:
            assert 0 < maxcor.sum() < usable.sum()
        # bounds of usable windows: equal to rounding of their magnitude, except where a
        # vertex divides by a nearly vanishing P_jk; there the exact box decides
        u = np.flatnonzero(usable)
        got, ref = np.hstack([lo[u], hi[u]]), np.hstack([ref_lo[u], ref_hi[u]])
        scale = np.abs(ref).max(axis=1)
        off = np.abs(got - ref).max(axis=1) > 1e-13 * scale
        assert off.sum() <= 3, off.sum()
        for i in np.flatnonzero(off):
            exact = np.hstack(_exact_bounds(covs[u[i]], normalize))
            closed, lapack = np.abs(got[i] - exact).max(), np.abs(ref[i] - exact).max()
            assert closed <= 2.0 * lapack, (u[i], closed, lapack)


@pytest.mark.parametrize("n", [2, 3])
def test_rank_guard_refuses_the_degenerate_windows_like_cholesky(n):
    covs = _degenerate(n)
    usable, _, _, _ = window_boxes(covs, n - 1)
    # dup, scaled, const, near, zeros, -I, NaN, inf, indefinite: refused; the two good kept
    assert usable.tolist() == [False] * 9 + [True, True]
    assert np.array_equal(usable, window_boxes_lapack(covs, n - 1)[0])


def test_closed_form_is_no_further_from_the_exact_box_than_lapack():
    covs = _windows(np.random.default_rng(3), 120, 3)
    usable, _, lo, hi = window_boxes(covs, 0)
    _, _, ref_lo, ref_hi = window_boxes_lapack(covs, 0)
    assert usable.all()
    err_closed, err_lapack = [], []
    for i, cov in enumerate(covs):
        ex_lo, ex_hi = (np.array(b) for b in _exact_bounds(cov, 0))
        ex = np.concatenate([ex_lo, ex_hi])
        err_closed.append(np.max(np.abs(np.concatenate([lo[i], hi[i]]) - ex) / np.abs(ex)))
        err_lapack.append(np.max(np.abs(np.concatenate([ref_lo[i], ref_hi[i]]) - ex) / np.abs(ex)))
    assert max(err_closed) < 1e-12
    assert np.median(err_closed) <= np.median(err_lapack) * 1.5
    assert max(err_closed) <= max(err_lapack) * 1.5


def test_a_stack_longer_than_a_chunk_equals_its_chunks_one_by_one():
    covs = _windows(np.random.default_rng(8), 2 * CHUNK + 5, 3)
    covs[CHUNK] = 0.0                                   # a refused window at a chunk's start
    whole = window_boxes_closed(covs, 2, MIN_PIVOT)
    parts = [window_boxes_closed(covs[s:s + CHUNK], 2, MIN_PIVOT)
             for s in range(0, len(covs), CHUNK)]
    for got, want in zip(whole, (np.concatenate(p) for p in zip(*parts, strict=True)), strict=True):
        assert np.array_equal(got, want, equal_nan=True)
    assert not whole[0][CHUNK] and whole[0][CHUNK + 1]


@pytest.mark.parametrize("n", [2, 3])
def test_extreme_scales_give_the_boxes_of_the_unscaled_windows(n):
    """Rows up to MAX_ABS (1e150) make entries whose products overflow float64: each
    window is scaled by a power of two first, so its box is the unscaled one."""
    covs = np.concatenate([_windows(np.random.default_rng(9), 300, n), _degenerate(n)])
    base = window_boxes(covs, 0)
    for scale in (2.0**400, 2.0**-450):           # exact: the very same bits
        for got, want in zip(window_boxes(covs * scale, 0), base, strict=True):
            assert np.array_equal(got, want, equal_nan=True), scale
    for scale in (1e140, 1e-140, 1e290):          # entries rounded: flags equal, bounds close
        usable, maxcor, lo, hi = window_boxes(covs * scale, 0)
        assert np.array_equal(usable, base[0]) and np.array_equal(maxcor, base[1]), scale
        assert usable.sum() == 300 + 2
        np.testing.assert_allclose(lo[usable], base[2][usable], rtol=1e-9)
        np.testing.assert_allclose(hi[usable], base[3][usable], rtol=1e-9)
        assert np.array_equal(usable, window_boxes_lapack(covs * scale, 0)[0]), scale


@pytest.mark.parametrize("k", [1, 2, CHUNK + 1])
def test_window_boxes_leaves_its_input_alone(k):
    covs = _windows(np.random.default_rng(k), k, 3)
    before = covs.copy()
    window_boxes(covs, 2)
    assert np.array_equal(covs, before)
