"""frisch-pair: Criterion 1 of Part I (two independent covariance matrices)."""

from __future__ import annotations

import numpy as np
import pytest

from frisch import estimators
from frisch.estimators import toolbox as pair

N = 100


def _rows_with_covariance(cov: np.ndarray, n_rows: int, rng: np.random.Generator) -> np.ndarray:
    """Rows whose sample covariance X^T X / N is exactly ``cov`` (any rank)."""
    lam, v = np.linalg.eigh(cov)
    keep = lam > 1e-9 * lam.max()
    factor = np.sqrt(lam[keep])[:, None] * v[:, keep].T          # (r, n), F^T F = cov
    q, _ = np.linalg.qr(rng.standard_normal((n_rows, int(keep.sum()))))
    return np.sqrt(n_rows) * q @ factor


def _feed(x1: np.ndarray, x2: np.ndarray) -> dict:
    est = estimators.create("frisch-pair", n=x1.shape[1])
    rows = np.vstack([np.column_stack([np.zeros(len(x1)), x1]),
                      np.column_stack([np.ones(len(x2)), x2])])
    est.update(rows)
    return est.estimate()


def test_exact_matrices_plus_known_noise_recover_a(rng):
    noise = np.array([1.0, 2.0, 0.5])
    out = pair.solve_pair(pair.TABLE1_SIGMA1 + np.diag(noise), pair.TABLE1_SIGMA2 + np.diag(noise))
    for key in ("a", "a1", "a2"):
        np.testing.assert_allclose(out[key], pair.TABLE1_A, rtol=0, atol=1e-10)
    assert out["distance"] < 1e-10
    np.testing.assert_allclose(out["noise1"], noise, atol=1e-9)
    np.testing.assert_allclose(out["noise2"], noise, atol=1e-9)


def test_exact_covariances_through_the_stream(rng):
    """Rows built to have the Table 1 covariances + unit noise exactly: a = (2, 0.5, 1)."""
    x1 = _rows_with_covariance(pair.TABLE1_SIGMA1 + np.eye(3), N, rng)
    x2 = _rows_with_covariance(pair.TABLE1_SIGMA2 + np.eye(3), N, rng)
    out = _feed(x1, x2)
    assert out["ready"] and out["samples1"] == N and out["samples2"] == N
    np.testing.assert_allclose(out["a"], pair.TABLE1_A, atol=1e-10)
    np.testing.assert_allclose(out["noise"], np.ones(3), atol=1e-8)
    assert out["distance"] < 1e-10


def test_exact_four_variables():
    rng = np.random.default_rng(3)
    a = np.array([0.7, -1.3, 2.0, 1.0])
    basis = np.linalg.svd(a[None, :])[2][1:]
    covs = []
    for _ in range(2):
        c = rng.standard_normal((3, 3))
        covs.append(basis.T @ (c @ c.T + 0.5 * np.eye(3)) @ basis)
    noise = np.array([0.3, 0.1, 0.6, 0.2])
    out = pair.solve_pair(covs[0] + np.diag(noise), covs[1] + np.diag(noise))
    np.testing.assert_allclose(out["a"], a, atol=1e-9)
    np.testing.assert_allclose(out["noise"], noise, atol=1e-9)


def test_table1_monte_carlo():
    """Part I Table 1: N = 100, 100 runs, unit-variance noise added to noise-free data.

    The paper's noise-free sequences are not published, only their covariances,
    so every run draws its own noise-free data with exactly those covariances.
    Our means must be unbiased for the true (2, 0.5) within 3 standard errors,
    agree with the table within 4 combined standard errors (the table's own
    estimate 2 of a_2, 0.4802 +- 0.0724 / sqrt(100), is already 2.7 of its
    standard errors from the truth) and the spreads must match within 1.6x.
    """
    rng = np.random.default_rng(2006)
    runs = 100
    a1, a2 = [], []
    for _ in range(runs):
        x1 = _rows_with_covariance(pair.TABLE1_SIGMA1, N, rng)
        x2 = _rows_with_covariance(pair.TABLE1_SIGMA2, N, rng)
        out = _feed(x1 + rng.standard_normal((N, 3)), x2 + rng.standard_normal((N, 3)))
        assert out["ready"]
        a1.append(out["a1"][:2])
        a2.append(out["a2"][:2])
    table = {  # mean, spread of (a_1, a_2) for estimates 1 and 2
        "a1": (np.array([2.0320, 0.4945]), np.array([0.1437, 0.0610])),
        "a2": (np.array([2.0305, 0.4802]), np.array([0.1424, 0.0724])),
    }
    for key, vals in (("a1", np.array(a1)), ("a2", np.array(a2))):
        mean, sd = vals.mean(axis=0), vals.std(axis=0, ddof=1)
        t_mean, t_sd = table[key]
        assert np.all(np.abs(mean - pair.TABLE1_A[:2]) < 3 * sd / np.sqrt(runs)), (key, mean)
        se = np.sqrt(sd**2 + t_sd**2) / np.sqrt(runs)
        assert np.all(np.abs(mean - t_mean) < 4 * se), (key, mean, t_mean, se)
        assert np.all((sd > t_sd / 1.6) & (sd < t_sd * 1.6)), (key, sd, t_sd)


def test_g_not_in_0_1_is_rejected_without_state_change(rng):
    est = estimators.create("frisch-pair", n=3)
    est.update(pair.FrischPair.simulate({"n": 3}, 50, rng))
    before = est.state()
    for g in (2.0, -1.0, 0.5):
        bad = np.array([[0.0, 1.0, 2.0, 3.0], [g, 1.0, 2.0, 3.0]])
        with pytest.raises(estimators.RowsError) as info:
            est.update(bad)
        assert info.value.code == "bad_rows"
    after = est.state()
    assert after["samples"] == before["samples"]
    assert after["data"]["s"].tobytes() == before["data"]["s"].tobytes()
    assert after["data"]["count"].tolist() == before["data"]["count"].tolist()


def test_not_ready_until_both_experiments_have_data(rng):
    est = estimators.create("frisch-pair", n=3)
    est.update(np.column_stack([np.zeros(20), rng.standard_normal((20, 3))]))
    out = est.estimate()
    assert out["ready"] is False and "g=1" in out["reason"]
    assert out["samples1"] == 20 and out["samples2"] == 0


def test_rank_deficient_experiment_is_not_ready(rng):
    x1 = _rows_with_covariance(pair.TABLE1_SIGMA1, N, rng)        # noise-free: singular
    x2 = rng.standard_normal((N, 3))
    out = _feed(x1, x2)
    assert out["ready"] is False and "positive definite" in out["reason"]
