"""eiv-filter: EIV interpolation (eq. 24-26) and recursive filtering (eq. 27-35), Part III."""

from __future__ import annotations

import numpy as np
import pytest

from frisch import estimators
from frisch.estimators import toolbox as ef

EX = ef.EXAMPLE1
ALPHA, BETA = EX["alpha"], EX["beta"]
NOISE = (EX["sigma_u"], EX["sigma_y"], EX["sigma_yu"])


def _noisy(cfg, n_rows, rng):
    u, y = ef.simulate_noise_free(cfg["alpha"], cfg["beta"], n_rows, rng)
    s2 = np.array([[cfg["sigma_u"], cfg["sigma_yu"]], [cfg["sigma_yu"], cfg["sigma_y"]]])
    rows = np.column_stack([u, y]) + rng.standard_normal((n_rows, 2)) @ np.linalg.cholesky(s2).T
    return rows, u, y


def _dense(rows, alpha, beta, su, sy, syu):
    """Eq. 24 and eq. 26 with dense matrices, straight from the slides."""
    length = rows.shape[0]
    g = ef.g_matrix(alpha, beta, length)
    s = np.kron(np.eye(length), np.array([[sy, syu], [syu, su]]))
    v = np.column_stack([rows[:, 1], rows[:, 0]]).reshape(-1)
    m = g @ s @ g.T
    v_hat = v - s @ g.T @ np.linalg.solve(m, g @ v)
    cov = s @ (np.eye(2 * length) - g.T @ np.linalg.solve(m, g @ s))
    return v_hat, np.diag(cov)


CASES = {
    "example1": EX,
    "n1-uncorrelated": {"alpha": [0.7], "beta": [0.5, 1.0], "sigma_u": 0.1, "sigma_y": 0.3,
                        "sigma_yu": 0.0},
}


@pytest.mark.parametrize("case", list(CASES))
def test_banded_interpolation_equals_dense_eq_24_26(case, rng):
    cfg = CASES[case]
    rows, _, _ = _noisy(cfg, 70, rng)
    noise = (cfg["sigma_u"], cfg["sigma_y"], cfg["sigma_yu"])
    out = ef.interpolate(rows, cfg["alpha"], cfg["beta"], *noise)
    v_hat, var = _dense(rows, cfg["alpha"], cfg["beta"], *noise)
    np.testing.assert_allclose(out["u_hat"], v_hat[1::2], atol=1e-12)
    np.testing.assert_allclose(out["y_hat"], v_hat[0::2], atol=1e-12)
    np.testing.assert_allclose(out["var_u"], var[1::2], atol=1e-12)
    np.testing.assert_allclose(out["var_y"], var[0::2], atol=1e-12)
    # the interpolated trajectory satisfies the model exactly (G v^* = 0)
    g = ef.g_matrix(cfg["alpha"], cfg["beta"], rows.shape[0])
    v_star = np.column_stack([out["y_hat"], out["u_hat"]]).reshape(-1)
    assert np.abs(g @ v_star).max() < 1e-12


@pytest.mark.parametrize("case", list(CASES))
def test_filter_is_the_last_sample_of_the_growing_interpolation(case, rng):
    """Problem 2: the recursion (eq. 30-35) equals eq. 24/26 on all samples seen so far."""
    cfg = CASES[case]
    n = len(cfg["alpha"])
    rows, _, _ = _noisy(cfg, 45, rng)
    noise = (cfg["sigma_u"], cfg["sigma_y"], cfg["sigma_yu"])
    est = estimators.create("eiv-filter", **cfg)
    for t in range(1, rows.shape[0] + 1):
        est.update(rows[t - 1: t])
        out = est.estimate()
        if t <= n:
            assert out["ready"] is False
            continue
        batch = ef.interpolate(rows[:t], cfg["alpha"], cfg["beta"], *noise)
        assert out["u_hat"] == pytest.approx(batch["u_hat"][-1], abs=1e-10)
        assert out["y_hat"] == pytest.approx(batch["y_hat"][-1], abs=1e-10)
        assert out["var_u"] == pytest.approx(batch["var_u"][-1], abs=1e-10)
        assert out["var_y"] == pytest.approx(batch["var_y"][-1], abs=1e-10)


def test_monte_carlo_error_variances_match_eq_26():
    """Example 1 model and noise, 100 runs of 400 samples (interpolation and filtering)."""
    rng = np.random.default_rng(2003)
    length, runs = 400, 100
    theory = ef.interpolate(np.zeros((length, 2)), ALPHA, BETA, *NOISE)
    interp_u, interp_y, filt_u, filt_y = [], [], [], []
    emp_u, emp_y, th_u, th_y, nis = [], [], [], [], []
    for _ in range(runs):
        rows, u, y = _noisy(EX, length, rng)
        out = ef.interpolate(rows, ALPHA, BETA, *NOISE, variances=False)
        interp_u.append((out["u_hat"] - u) ** 2)
        interp_y.append((out["y_hat"] - y) ** 2)
        est = estimators.create("eiv-filter", **EX, window=length)
        est.update(rows)
        e = est.estimate()
        filt_u.append((np.array(e["u_hat_recent"]) - u) ** 2)
        filt_y.append((np.array(e["y_hat_recent"]) - y) ** 2)
        emp_u.append(e["var_u_empirical"])
        emp_y.append(e["var_y_empirical"])
        th_u.append(e["var_u_theory_mean"])
        th_y.append(e["var_y_theory_mean"])
        nis.append(e["nis"])

    def check(sq_err, expected, k=3.0):
        sq_err = np.asarray(sq_err)
        per_run = sq_err.mean(axis=1)                 # errors are correlated in time
        se = per_run.std(ddof=1) / np.sqrt(runs)
        assert abs(per_run.mean() - expected) < k * se, (per_run.mean(), expected, se)

    check(interp_u, theory["var_u"].mean())
    check(interp_y, theory["var_y"].mean())
    # the variance profile of eq. 26 at the ends of the batch (larger than inside)
    check(np.asarray(interp_u)[:, -1:], theory["var_u"][-1], k=3.5)
    check(np.asarray(interp_y)[:, :1], theory["var_y"][0], k=3.5)
    assert theory["var_y"][0] > 2 * theory["var_y"][length // 2]
    # filtering: truth-based and innovation-based (no truth) error variances
    check(filt_u, np.mean(th_u))
    check(filt_y, np.mean(th_y))
    for emp, th in ((emp_u, th_u), (emp_y, th_y)):
        emp = np.asarray(emp)
        assert abs(emp.mean() - np.mean(th)) < 3.5 * emp.std(ddof=1) / np.sqrt(runs)
    nis = np.asarray(nis)
    assert abs(nis.mean() - 1.0) < 3.5 * nis.std(ddof=1) / np.sqrt(runs)


def test_interpolation_beats_filtering_and_both_beat_the_raw_noise():
    est = estimators.create("eiv-filter", **EX)
    est.update(np.zeros((200, 2)))
    out = est.estimate()
    assert out["interp_var_u"] < out["var_u"] < EX["sigma_u"]
    assert out["interp_var_y"] < out["var_y"] < EX["sigma_y"]


def test_wrong_noise_level_is_flagged(rng):
    true = {**EX, "sigma_u": 4 * EX["sigma_u"], "sigma_y": 4 * EX["sigma_y"],
            "sigma_yu": 4 * EX["sigma_yu"]}
    rows, _, _ = _noisy(true, 600, rng)
    est = estimators.create("eiv-filter", **EX)
    est.update(rows)
    out = est.estimate()
    assert "innovations_too_large" in out["flags"]
    assert out["nis"] > 2.0
    good = estimators.create("eiv-filter", **EX)
    good.update(_noisy(EX, 600, rng)[0])
    assert not good.estimate().get("flags")


def test_window_and_readiness(rng):
    est = estimators.create("eiv-filter", **EX, window=5)
    rows, _, _ = _noisy(EX, 20, rng)
    est.update(rows[:3])
    out = est.estimate()
    assert out["ready"] is False and out["reason"]
    est.update(rows[3:])
    out = est.estimate()
    assert out["ready"] is True
    assert len(out["u_hat_recent"]) == 5 and out["u_hat_recent"][-1] == out["u_hat"]


def test_config_is_normalised():
    est = estimators.create("eiv-filter", alpha=[0.5], beta=np.array([1, 2]), sigma_u=1,
                            sigma_y=2)
    assert est.config.beta == (1.0, 2.0) and est.config.sigma_yu == 0.0
    with pytest.raises(estimators.ConfigError) as info:
        estimators.create("eiv-filter", alpha=[0.5], beta=[1.0, 2.0], sigma_u=1.0)
    assert info.value.param == "sigma_y"
