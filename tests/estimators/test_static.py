"""Kind ``frisch``: covariance accumulation and the total simplex."""

from __future__ import annotations

import math

import numpy as np
import pytest

from frisch import estimators
from frisch.estimators.static import bbrf_paper_rows, frisch_set, paper_alpha, paper_noise_variances

ALPHA = np.array([1.5, 1.2])


def _population_cov(delta: float = 0.3) -> np.ndarray:
    """Covariance of the paper's model with real noise: exact part + diag noise."""
    a = paper_alpha(3)
    basis = np.vstack([np.eye(2), -a[None, :]])         # x = basis @ (x1, x2)
    return basis @ basis.T + np.diag(paper_noise_variances(3, delta))


def _barycentric(vertices: np.ndarray, point: np.ndarray) -> np.ndarray:
    n = vertices.shape[0]
    return np.linalg.solve(np.vstack([vertices.T, np.ones(n)]), np.append(point, 1.0))


def test_covariance_is_mean_of_outer_products(rng):
    x = rng.standard_normal((500, 4)) + 3.0
    est = estimators.create("frisch", n=4)
    for chunk in np.array_split(x, [1, 7, 200, 201]):
        est.update(chunk)
    np.testing.assert_allclose(est.covariance(), x.T @ x / 500, rtol=1e-12)


def test_forgetting_equals_normalised_gain_recursion(rng):
    """RFS eq. 25-26 row by row: gamma_k = gamma_{k-1} / (lambda + gamma_{k-1}), gamma_1 = 1."""
    lam = 0.97
    x = rng.standard_normal((300, 3)) @ np.array([[1, 0.5, 0], [0, 1, 0.3], [0, 0, 1]])
    cov = np.zeros((3, 3))
    gain = math.inf
    for k, row in enumerate(x):
        gain = 1.0 if k == 0 else gain / (lam + gain)
        cov = cov + gain * (np.outer(row, row) - cov)
    est = estimators.create("frisch", n=3, forgetting=lam)
    est.update(x[:100])
    est.update(x[100:])
    np.testing.assert_allclose(est.covariance(), cov, rtol=1e-11)
    assert est.estimate()["effective_samples"] == pytest.approx(
        (1 - lam**300) / (1 - lam), rel=1e-12)


def test_demean_with_large_offset_and_forgetting(rng):
    lam = 0.99
    x = rng.standard_normal((400, 3)) * [1.0, 2.0, 0.5] + 1e6
    w = lam ** np.arange(399, -1, -1)
    mean = (w[:, None] * x).sum(0) / w.sum()
    xc = x - mean
    expect = (w[:, None] * xc).T @ xc / w.sum()
    est = estimators.create("frisch", n=3, forgetting=lam, demean=True)
    for chunk in np.array_split(x, [3, 150, 151]):
        est.update(chunk)
    np.testing.assert_allclose(est.covariance(), expect, rtol=1e-7)
    # about zero instead, the offset dominates and the simplex is meaningless
    raw = estimators.create("frisch", n=3)
    raw.update(x)
    assert raw.covariance()[0, 0] > 1e11


def test_estimate_is_the_frisch_set_of_the_covariance(rng):
    x = bbrf_paper_rows(1000, rng)
    est = estimators.create("frisch", n=3)
    est.update(x)
    out = est.estimate()
    fs = frisch_set(x.T @ x / 1000, 2)
    assert out["ready"] is True and out["samples"] == 1000 and out["n"] == 3
    np.testing.assert_allclose(out["vertices"], fs.vertices, rtol=1e-10)
    v = np.array(out["vertices"])
    np.testing.assert_allclose(out["lower"], v.min(axis=0), rtol=1e-12)
    np.testing.assert_allclose(out["upper"], v.max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(out["center"], (v.min(axis=0) + v.max(axis=0)) / 2, rtol=1e-12)
    assert out["box_volume"] == pytest.approx(np.prod(v.max(axis=0) - v.min(axis=0)), rel=1e-12)
    assert out["simplex_volume"] == pytest.approx(fs.simplex_volume, rel=1e-10)
    assert out["maxcor_one"] is True and out["coefficients"] == [0, 1]
    assert "flags" not in out


def test_normalize_picks_the_coefficient_fixed_to_one(rng):
    x = bbrf_paper_rows(800, rng)
    last = estimators.create("frisch", n=3)
    first = estimators.create("frisch", n=3, normalize=0)
    neg = estimators.create("frisch", n=3, normalize=-3)
    for e in (last, first, neg):
        e.update(x)
    v_last = np.array(last.estimate()["vertices"])            # (a1, a2) with a3 = 1
    v_first = np.array(first.estimate()["vertices"])          # (a2, a3) with a1 = 1
    np.testing.assert_allclose(v_first[:, 0], v_last[:, 1] / v_last[:, 0], rtol=1e-10)
    np.testing.assert_allclose(v_first[:, 1], 1.0 / v_last[:, 0], rtol=1e-10)
    assert first.estimate()["coefficients"] == [1, 2]
    assert neg.config.normalize == 0 and neg.estimate() == first.estimate()


def test_total_simplex_contains_truth_monte_carlo():
    """Real noise, delta = 0.3, N = 2000: truth inside in every run; means match the
    population simplex within 4 standard errors of the Monte Carlo mean."""
    pop = frisch_set(_population_cov(), 2)
    pop_bary = _barycentric(pop.vertices, ALPHA).min()
    pop_center = (pop.lower + pop.upper) / 2
    rng = np.random.default_rng(20261213)
    runs, n_rows = 120, 2000
    bary, centers = [], []
    for _ in range(runs):
        est = estimators.create("frisch", n=3)
        est.update(bbrf_paper_rows(n_rows, rng))
        out = est.estimate()
        assert out["maxcor_one"]
        assert all(s >= t for s, t in zip(out["max_noise_variances"],
                                          paper_noise_variances(), strict=True))
        bary.append(_barycentric(np.array(out["vertices"]), ALPHA).min())
        centers.append(out["center"])
    bary, centers = np.array(bary), np.array(centers)
    assert bary.min() > 0.0                                  # truth inside every simplex
    se = bary.std(ddof=1) / math.sqrt(runs)
    assert abs(bary.mean() - pop_bary) < 4 * se + 1e-3, (bary.mean(), pop_bary, se)
    se_c = centers.std(axis=0, ddof=1) / math.sqrt(runs)
    assert (np.abs(centers.mean(axis=0) - pop_center) < 4 * se_c + 1e-3).all()


def test_maxcor_flag_for_positively_equicorrelated_data(rng):
    chol = np.linalg.cholesky(np.full((3, 3), 0.5) + 0.5 * np.eye(3))
    est = estimators.create("frisch", n=3)
    est.update(rng.standard_normal((5000, 3)) @ chol.T)
    out = est.estimate()
    assert out["maxcor_one"] is False and out["maxcor_margin"] < 0
    assert "maxcor_not_one" in out["flags"]
    assert out["ready"] is True                      # numbers are still served, flagged


def test_not_ready_until_covariance_is_positive_definite(rng):
    est = estimators.create("frisch", n=3)
    out = est.estimate()
    assert out["ready"] is False and out["lower"] is None and out["reason"]
    est.update(rng.standard_normal((2, 3)))
    out = est.estimate()
    assert out["ready"] is False and "positive definite" in out["reason"]
    est.update(rng.standard_normal((1, 3)))
    assert est.estimate()["ready"] is True


def test_overflowing_rows_are_rejected_without_state_change(rng):
    est = estimators.create("frisch", n=3)
    est.update(rng.standard_normal((10, 3)))
    before = est.state()
    with pytest.raises(estimators.RowsError) as info:
        est.update(np.full((2, 3), 1e200))
    assert info.value.code == "degenerate"
    after = est.state()
    assert after["samples"] == before["samples"]
    np.testing.assert_array_equal(after["data"]["scatter"], before["data"]["scatter"])
