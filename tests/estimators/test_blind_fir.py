"""blind-fir: blind two-channel FIR identification in unbalanced noise (Part III, eq. 1-11)."""

from __future__ import annotations

import numpy as np
import pytest

from frisch import estimators
from frisch.estimators import toolbox as bf

H1 = np.array([1.0, 0.8, 0.3])          # zeros -0.4 +- 0.37i
H2 = np.array([0.5, -1.0, 0.6])         # zeros  1.0 +- 0.45i: no common zero with H1
S1 = 0.1 * float(H1 @ H1)               # 10 dB SNR on channel 1
S2 = 0.3 * float(H2 @ H2)               # 5.2 dB SNR on channel 2 (unbalanced)


def _exact_covariance(h1, h2, s1, s2, k):
    """Covariance of [y1(t-k) .. y1(t), y2(t-k) .. y2(t)] for a white unit input."""
    hs = (h1, h2)
    m = k + 1

    def cross(a, b, lag):            # E[y_a(t) y_b(t - lag)]
        return sum(a[i] * b[i - lag] for i in range(a.size) if 0 <= i - lag < b.size)

    out = np.zeros((2 * m, 2 * m))
    for i in range(2):
        for j in range(2):
            for p in range(m):
                for q in range(m):
                    out[i * m + p, j * m + q] = cross(hs[i], hs[j], p - q)
    return out + np.diag(np.r_[np.full(m, s1), np.full(m, s2)])


@pytest.mark.parametrize(
    ("h1", "h2"),
    [(H1, H2), (np.array([1.0, -1.2, 0.5, 0.2]), np.array([0.7, 0.9, 0.3, -0.4]))],
    ids=["n2", "n3"],
)
def test_exact_covariance_recovers_channels_and_noise(h1, h2):
    n = h1.size - 1
    out = bf.solve_blind_fir(_exact_covariance(h1, h2, 0.2, 0.7, n + 1), n)
    assert out["ready"]
    g1, g2 = bf.normalize_channels(h1, h2)
    np.testing.assert_allclose(out["h1"], g1, atol=1e-6)
    np.testing.assert_allclose(out["h2"], g2, atol=1e-6)
    assert out["sigma_1"] == pytest.approx(0.2, abs=1e-6)
    assert out["sigma_2"] == pytest.approx(0.7, abs=1e-6)
    assert out["cost"] < 1e-7      # J has a kink at P* (double kernel of Sigma_{n+1})
    h = np.concatenate([out["h1"], out["h2"]])
    assert np.linalg.norm(h) == pytest.approx(1.0, abs=1e-12)
    assert h[np.argmax(np.abs(h))] > 0


def test_normalization_sign_and_scale():
    g1, g2 = bf.normalize_channels(-3 * H1, -3 * H2)
    h = np.concatenate([g1, g2])
    assert np.linalg.norm(h) == pytest.approx(1.0)
    assert h[np.argmax(np.abs(h))] > 0
    assert bf.channel_error(H1, H2, g1, g2) < 1e-12


def _naive_balanced(rows, n):
    """The classical cross-relation estimate: least eigenvector of Sigma_n (balanced noise)."""
    y1, y2 = rows[:, 0], rows[:, 1]
    cols = [y1[k: y1.size - n + k] for k in range(n + 1)] + \
           [y2[k: y2.size - n + k] for k in range(n + 1)]
    x = np.column_stack(cols)
    theta = np.linalg.eigh(x.T @ x)[1][:, 0]
    return -theta[n + 1:][::-1], theta[: n + 1][::-1]


def _monte_carlo(n_rows, runs, seed):
    rng = np.random.default_rng(seed)
    err, naive, sig = [], [], []
    for _ in range(runs):
        rows = bf.simulate_channels(H1, H2, S1, S2, n_rows, rng)
        est = estimators.create("blind-fir", n=2)
        est.update(rows)
        out = est.estimate()
        assert out["ready"], out
        err.append(bf.channel_error(H1, H2, out["h1"], out["h2"]))
        naive.append(bf.channel_error(H1, H2, *_naive_balanced(rows, 2)))
        sig.append([out["sigma_1"], out["sigma_2"]])
    return np.array(err), np.array(naive), np.array(sig)


def test_channel_error_small_and_shrinking_with_n():
    runs = 40
    e_short, _, _ = _monte_carlo(2000, runs, seed=21)
    e_long, naive_long, sig = _monte_carlo(8000, runs, seed=22)
    se_short = e_short.std(ddof=1) / np.sqrt(runs)
    se_long = e_long.std(ddof=1) / np.sqrt(runs)
    # 4x the data: the error should halve (1/sqrt(N)); require a drop below 0.8x that is
    # larger than 3 standard errors of the difference
    assert 0.8 * e_short.mean() - e_long.mean() > 3 * np.hypot(0.8 * se_short, se_long)
    assert e_long.mean() < 0.05
    # the balanced-noise (plain least eigenvector) method is biased: worse by far
    assert naive_long.mean() > 3 * e_long.mean()
    # noise variances unbiased within the spread
    se = sig.std(axis=0, ddof=1) / np.sqrt(runs)
    assert np.all(np.abs(sig.mean(axis=0) - [S1, S2]) < 3.5 * se), (sig.mean(axis=0), se)


def test_not_ready_and_fresh():
    est = estimators.create("blind-fir", n=2)
    assert est.estimate()["ready"] is False
    est.update(np.ones((5, 2)))
    out = est.estimate()
    assert out["ready"] is False and out["regressors"] == 2


def test_split_stream_bitwise_identical(rng):
    rows = bf.BlindFIR.simulate({"n": 2}, 400, rng)
    one = estimators.create("blind-fir", n=2)
    one.update(rows)
    many = estimators.create("blind-fir", n=2)
    for chunk in np.array_split(rows, [1, 2, 3, 250]):
        many.update(chunk)
    assert one.state()["data"]["s"].tobytes() == many.state()["data"]["s"].tobytes()
    assert one.estimate() == many.estimate()
