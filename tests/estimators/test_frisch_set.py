"""Frisch solution set of a covariance matrix (frisch.estimators.static.frisch_set).

Checked against the papers' own formulations: the OLS vertices and maximal
noise variances against n determinant ratios (BBRF eq. 6) and n SVD null
spaces (eq. 10); the closed-form simplex volume against the determinant of
eq. 8; Kalman's test against a brute-force search over sign changes
(GDS Theorem 2); and the meaning of the test: when it passes every Frisch
solution lies in the simplex (GDS Theorem 3), when it fails some do not.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from frisch.estimators.static import (
    bbrf_paper_rows,
    box_volume,
    frisch_set,
    kalman_test,
    paper_noise_variances,
    reference_vertices,
    simplex_volume_eq8,
    solution_sets,
    window_boxes,
)


def _random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.standard_normal((3 * n, n)) * rng.uniform(0.2, 3.0, n)
    return a.T @ a / (3 * n)


def _frobenius_brute(p: np.ndarray) -> bool:
    n = p.shape[0]
    for signs in itertools.product((1.0, -1.0), repeat=n - 1):
        s = np.array((1.0, *signs))
        if (p * np.outer(s, s) > 0).all():
            return True
    return False


def _frobenius_cov(rng: np.random.Generator, n: int) -> np.ndarray:
    """A covariance whose inverse is entrywise positive after random sign changes."""
    b = rng.uniform(0.1, 1.0, (n, n))
    p = b @ b.T + np.diag(rng.uniform(0.1, 1.0, n))
    s = rng.choice([-1.0, 1.0], n)
    return np.linalg.inv(p * np.outer(s, s))


@pytest.mark.parametrize("n", [2, 3, 4, 7])
def test_vertices_and_noise_match_det_ratio_and_svd(n, rng):
    for _ in range(5):
        cov = _random_spd(rng, n)
        for k in range(n):
            fs = frisch_set(cov, k)
            ref_v, ref_noise = reference_vertices(cov, k)
            assert fs.ok and fs.bounded
            np.testing.assert_allclose(fs.vertices, ref_v, rtol=1e-8, atol=1e-10)
            np.testing.assert_allclose(fs.max_noise, ref_noise, rtol=1e-10)
            np.testing.assert_allclose(fs.lower, ref_v.min(axis=0), rtol=1e-8, atol=1e-10)
            np.testing.assert_allclose(fs.upper, ref_v.max(axis=0), rtol=1e-8, atol=1e-10)


def test_ols_vertices_are_frisch_solutions(rng):
    """Sigma - sigma_j^2 e_j e_j^T is PSD and singular with the vertex in its kernel (eq. 5)."""
    cov = _random_spd(rng, 5)
    fs = frisch_set(cov, 4)
    for j in range(5):
        mod = cov.copy()
        mod[j, j] -= fs.max_noise[j]
        eig = np.linalg.eigvalsh(mod)
        assert eig[0] > -1e-12 * eig[-1] and abs(eig[0]) < 1e-12 * eig[-1]
        a = np.insert(fs.vertices[j], 4, 1.0)
        assert np.linalg.norm(mod @ a) < 1e-10 * np.linalg.norm(a) * eig[-1]


@pytest.mark.parametrize("n", [2, 3, 5, 8])
def test_closed_form_simplex_volume_equals_eq8(n, rng):
    for _ in range(4):
        cov = _random_spd(rng, n)
        fs = frisch_set(cov, n - 1)
        assert fs.simplex_volume == pytest.approx(simplex_volume_eq8(fs.vertices), rel=1e-8)
        # the box contains the simplex, so its volume is at least the simplex's
        assert fs.box_volume >= fs.simplex_volume * (1 - 1e-12)
        assert fs.box_volume == pytest.approx(np.prod(fs.upper - fs.lower), rel=1e-12)


def test_kalman_test_matches_brute_force_sign_search(rng):
    seen = {True: 0, False: 0}
    for trial in range(300):
        n = 3 + trial % 3
        cov = _frobenius_cov(rng, n) if trial % 2 else _random_spd(rng, n)
        p = np.linalg.inv(cov)
        expect = _frobenius_brute(p)
        ok, margin = kalman_test(p)
        assert bool(ok) is expect
        assert (margin > 0) == expect
        assert frisch_set(cov, n - 1).maxcor_one is expect
        # the orthant form used for windows agrees
        usable, maxcor, _, _ = window_boxes(cov[None], n - 1)
        assert usable[0] and bool(maxcor[0]) is expect
        seen[expect] += 1
    assert seen[True] > 100 and seen[False] > 50


def test_three_positively_correlated_variables_fail_kalman():
    """n = 3: Frobenius-like iff P01 P02 P12 > 0; equicorrelation 0.5 gives < 0."""
    cov = np.full((3, 3), 0.5) + 0.5 * np.eye(3)
    fs = frisch_set(cov, 2)
    p = np.linalg.inv(cov)
    assert p[0, 1] * p[0, 2] * p[1, 2] < 0
    assert not fs.maxcor_one and fs.maxcor_margin < 0


def _frisch_solutions(cov: np.ndarray, normalize: int, rng: np.random.Generator,
                      count: int) -> np.ndarray:
    """Random points of the Frisch solution set: Sigma - t diag(d) singular, PSD."""
    n = cov.shape[0]
    p = np.linalg.inv(cov)
    free = [i for i in range(n) if i != normalize]
    out = []
    for _ in range(count):
        d = rng.exponential(1.0, n) * (rng.random(n) < 0.8)
        if not d.any():
            continue
        r = np.sqrt(d)
        t = 1.0 / np.linalg.eigvalsh(r[:, None] * p * r[None, :])[-1]
        w, v = np.linalg.eigh(cov - t * np.diag(d))
        a = v[:, 0]
        out.append(a[free] / a[normalize])
    return np.array(out)


def _barycentric(vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
    n = vertices.shape[0]
    mat = np.vstack([vertices.T, np.ones(n)])
    rhs = np.vstack([points.T, np.ones(points.shape[0])])
    return np.linalg.solve(mat, rhs).T


def test_solutions_lie_in_simplex_when_kalman_passes(rng):
    for n in (3, 4, 6):
        cov = _frobenius_cov(rng, n)
        fs = frisch_set(cov, n - 1)
        assert fs.maxcor_one
        pts = _frisch_solutions(cov, n - 1, rng, 400)
        bary = _barycentric(fs.vertices, pts)
        assert bary.min() > -1e-7, bary.min()


def test_some_solutions_leave_simplex_when_kalman_fails(rng):
    cov = np.full((3, 3), 0.5) + 0.5 * np.eye(3)
    fs = frisch_set(cov, 2)
    pts = _frisch_solutions(cov, 2, rng, 400)
    bary = _barycentric(fs.vertices, pts)
    assert bary.min() < -0.05


def test_paper_window_simplex_contains_truth():
    """Exact rows + diag noise: alpha is a Frisch solution, inside the simplex (Theorem 1)."""
    rng = np.random.default_rng(2)
    alpha = np.array([1.5, 1.2])
    k, m = 2000, 20
    x = bbrf_paper_rows(k * m, rng, noise=False).reshape(k, m, 3)
    covs = np.matmul(np.swapaxes(x, 1, 2), x) / m + np.diag(paper_noise_variances())
    sets = solution_sets(covs, 2)
    acc = sets.maxcor_one
    assert acc.mean() > 0.99
    for j in np.flatnonzero(acc)[:300]:
        assert _barycentric(sets.vertices[j], alpha[None]).min() > -1e-9
    assert ((sets.lower[acc] <= alpha + 1e-12) & (alpha <= sets.upper[acc] + 1e-12)).all()


def test_stack_paths_agree_and_flag_bad_matrices(rng):
    n = 4
    covs = np.stack([_random_spd(rng, n) for _ in range(12)] + [_frobenius_cov(rng, n)])
    covs[3] = np.diag([1.0, 1.0, -1.0, 1.0])                  # indefinite
    covs[5, 0, 0] = np.inf                                     # not finite
    covs[7] = np.ones((n, n))                                  # singular
    sets = solution_sets(covs, 1)
    usable, maxcor, lo, hi = window_boxes(covs, 1)
    assert not sets.ok[[3, 5, 7]].any() and not usable[[3, 5, 7]].any()
    good = np.flatnonzero(usable)
    assert len(good) == 10
    np.testing.assert_array_equal(usable, sets.ok & sets.bounded)
    np.testing.assert_array_equal(maxcor, sets.maxcor_one)
    np.testing.assert_allclose(lo[good], sets.lower[good], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(hi[good], sets.upper[good], rtol=1e-10, atol=1e-12)
    for j in good:
        one = frisch_set(covs[j], 1)
        np.testing.assert_allclose(one.vertices, sets.vertices[j], rtol=1e-10, atol=1e-12)
        assert one.simplex_volume == pytest.approx(float(sets.simplex_volume[j]), rel=1e-10)
        assert one.maxcor_margin == pytest.approx(float(sets.maxcor_margin[j]), rel=1e-10)
    assert not frisch_set(covs[3], 1).ok and not frisch_set(covs[5], 1).ok


def test_box_volume_of_empty_box_is_zero():
    assert box_volume(np.array([0.0, 1.0]), np.array([2.0, 4.0])) == 6.0
    # eq. 15 with |mu - gamma| would say 2 * 3 = 6 here
    assert box_volume(np.array([0.0, 4.0]), np.array([2.0, 1.0])) == 0.0


def test_volumes_stay_finite_in_high_dimension(rng):
    n = 60
    cov = _random_spd(rng, n)
    fs = frisch_set(cov, n - 1)
    assert fs.ok
    assert math.isfinite(fs.simplex_volume) and math.isfinite(fs.box_volume)
