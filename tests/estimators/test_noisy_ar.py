"""noisy-ar: AR(n) in white noise (Part III, eq. 12-17) with high-order Yule-Walker choice."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import toeplitz
from scipy.signal import lfilter

from frisch import estimators
from frisch.estimators import toolbox as noisy_ar

AR2 = np.array([1.5, -0.8])                       # poles 0.894 exp(+-i 0.57)
AR4 = noisy_ar.default_alpha(4)                   # poles 0.85 exp(+-i pi/5), 0.85 exp(+-i 3pi/5)


def _exact_autocov(alpha: np.ndarray, sigma_e: float, lags: int) -> np.ndarray:
    imp = np.zeros(6000)
    imp[0] = 1.0
    h = lfilter([1.0], np.concatenate([[1.0], -alpha]), imp)
    return np.array([sigma_e * np.dot(h[: h.size - k], h[k:]) for k in range(lags + 1)])


@pytest.mark.parametrize("alpha", [AR2, AR4], ids=["ar2", "ar4"])
def test_exact_covariance_recovers_the_model(alpha):
    n = alpha.size
    q = n
    sigma_e, sigma_w = 0.7, 2.3
    r = _exact_autocov(alpha, sigma_e, n + q)
    r[0] += sigma_w
    out = noisy_ar.solve_noisy_ar(toeplitz(r), n, q)
    assert out["ready"]
    np.testing.assert_allclose(out["alpha"], alpha, atol=1e-9)
    assert out["sigma_e"] == pytest.approx(sigma_e, abs=1e-9)
    assert out["sigma_w"] == pytest.approx(sigma_w, abs=1e-9)
    assert out["cost"] < 1e-20
    assert out["stable"] is True
    # plain Yule-Walker (sigma_w = 0 end of the family) is biased towards zero
    assert np.abs(out["alpha_yw"] - alpha).max() > 0.1


def test_noise_free_covariance_puts_sigma_w_at_zero():
    r = _exact_autocov(AR2, 1.0, 4)
    out = noisy_ar.solve_noisy_ar(toeplitz(r), 2, 2)
    assert out["sigma_w"] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(out["alpha"], AR2, atol=1e-8)
    np.testing.assert_allclose(out["alpha_yw"], AR2, atol=1e-8)


def _monte_carlo(alpha, snr_db, n_rows, runs, seed):
    rng = np.random.default_rng(seed)
    n = alpha.size
    vx = noisy_ar.ar_variance(alpha, 1.0)
    sigma_w = vx / 10 ** (snr_db / 10)
    burn = 500
    e = rng.standard_normal((runs, n_rows + burn))
    x = lfilter([1.0], np.concatenate([[1.0], -alpha]), e, axis=1)[:, burn:]
    y = x + rng.standard_normal((runs, n_rows)) * np.sqrt(sigma_w)
    res = {"alpha": [], "alpha_yw": [], "sigma_w": [], "sigma_e": []}
    for run in range(runs):
        est = estimators.create("noisy-ar", n=n)
        est.update(y[run][:, None])
        out = est.estimate()
        assert out["ready"], out
        for key in res:
            res[key].append(out[key])
    return {k: np.array(v) for k, v in res.items()}, sigma_w


@pytest.mark.parametrize(
    ("alpha", "snr_db", "n_rows"),
    [(AR2, 0.0, 2000), (AR4, 3.0, 4000)],
    ids=["ar2-0dB", "ar4-3dB"],
)
def test_monte_carlo_unbiased_where_yule_walker_is_biased(alpha, snr_db, n_rows):
    runs = 100
    res, sigma_w = _monte_carlo(alpha, snr_db, n_rows, runs, seed=11)
    se = res["alpha"].std(axis=0, ddof=1) / np.sqrt(runs)
    bias = res["alpha"].mean(axis=0) - alpha
    assert np.all(np.abs(bias) < 3.5 * se), (bias, se)
    # plain Yule-Walker on the noisy data: visibly biased (many standard errors)
    se_yw = res["alpha_yw"].std(axis=0, ddof=1) / np.sqrt(runs)
    bias_yw = res["alpha_yw"].mean(axis=0) - alpha
    worst = np.argmax(np.abs(alpha))
    assert abs(bias_yw[worst]) > 20 * se_yw[worst], (bias_yw, se_yw)
    assert abs(bias_yw[worst]) > 5 * abs(bias[worst])
    for key, true in (("sigma_w", sigma_w), ("sigma_e", 1.0)):
        v = res[key]
        assert abs(v.mean() - true) < 3.5 * v.std(ddof=1) / np.sqrt(runs), (key, v.mean(), true)


def test_spread_shrinks_with_n():
    small, _ = _monte_carlo(AR2, 0.0, 1000, 40, seed=5)
    large, _ = _monte_carlo(AR2, 0.0, 8000, 40, seed=6)
    # sd ~ 1/sqrt(N): an 8x longer record must at least halve the spread
    assert np.all(large["alpha"].std(axis=0) < 0.5 * small["alpha"].std(axis=0))


def test_not_ready_until_enough_regressors():
    est = estimators.create("noisy-ar", n=2, q=3)
    est.update(np.ones((6, 1)))
    out = est.estimate()
    assert out["ready"] is False and "regressors" in out["reason"]
    assert out["regressors"] == 1


def test_rows_in_any_split_give_bitwise_identical_state(rng):
    y = noisy_ar.NoisyAR.simulate({"n": 3}, 300, rng)
    one = estimators.create("noisy-ar", n=3)
    one.update(y)
    many = estimators.create("noisy-ar", n=3)
    for chunk in np.array_split(y, [1, 2, 7, 100, 101]):
        many.update(chunk)
    assert one.state()["data"]["s"].tobytes() == many.state()["data"]["s"].tobytes()
    assert one.estimate() == many.estimate()


def test_q_defaults_to_n():
    est = estimators.create("noisy-ar", n=3)
    assert est.config.q == 3
