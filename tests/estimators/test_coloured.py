"""frisch-coloured and rfs-coloured: the paper's example (Linden & Burnham 2008, eq. 61-62).

Monte Carlo tolerances are standard errors of the mean computed from the runs'
own spread (fixed seeds). The input is AR(1) with pole 0.5 (identifiable)
except where a white input is the point of the test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from frisch import estimators
from frisch.estimators import coloured as cc
from frisch.estimators.coloured import coloured_rows, true_rho

N = 10_000
RUNS = 400         # offline Monte Carlo (cheap: one solve per stream, ~10 ms)
RFS_RUNS = 3       # recursive runs (a Python loop per sample: ~0.15 ms each)
TRUE_THETA = np.array([-0.8, 2.0])
TRUE_SIGMA = 1.0
CFG = {"na": 1, "nb": 1, "l": 2}


def _offline(rows, **cfg):
    est = estimators.create("frisch-coloured", **{**CFG, **cfg})
    est.update(rows)
    return est.estimate()


def _rfs(rows, **cfg):
    est = estimators.create("rfs-coloured", **{**CFG, **cfg})
    est.update(rows)
    return est.estimate()


@pytest.fixture(scope="module")
def offline_mc():
    return [_offline(coloured_rows(N, np.random.default_rng(1000 + s))) for s in range(RUNS)]


@pytest.fixture(scope="module")
def white_mc():
    return [_offline(coloured_rows(N, np.random.default_rng(2000 + s), white_input=True))
            for s in range(20)]


@pytest.fixture(scope="module")
def rfs_pairs():
    out = []
    for s in range(RFS_RUNS):
        rows = coloured_rows(N, np.random.default_rng(3000 + s))
        out.append((_rfs(rows), _offline(rows)))
    return out


# ------------------------------------------------------------------ simulation
def test_simulated_noise_has_the_papers_covariances():
    rows = coloured_rows(200_000, np.random.default_rng(5))
    rng = np.random.default_rng(5)
    # the output noise alone, same generator recipe: r(0) = 1/(1-0.49), r(1) = 0.7 r(0)
    v = signal.lfilter([1.0], [1.0, -0.7], rng.standard_normal(200_000))
    r0, r1 = float(v @ v) / v.size, float(v[1:] @ v[:-1]) / v.size
    np.testing.assert_allclose(true_rho(1), [1.0 / 0.51, 0.7 / 0.51])
    assert abs(r0 - 1.96) < 0.05 and abs(r1 - 1.37) < 0.05
    # var u = var u0 + sigma_u = 2, the lag-1 input covariance 0.5 (u~ is white)
    u = rows[:, 0]
    assert abs(u.var() - 2.0) < 0.04
    assert abs(float(u[1:] @ u[:-1]) / u.size - 0.5) < 0.03


def test_regressor_layout_matches_the_paper():
    """z_i = [-y_i .. -y_{i-na}, u_{i-1} .. u_{i-nb-l}] (eq. 10, 24, 30), split anywhere."""
    lay = cc.Layout(2, 1, 3)
    x = np.random.default_rng(0).standard_normal((12, 2))
    z = lay.regressors(np.zeros((0, 2)), x)
    assert z.shape == (12 - lay.history, lay.n)
    i = lay.history + 2
    row = z[2]
    np.testing.assert_array_equal(row[:3], -x[[i, i - 1, i - 2], 1])
    np.testing.assert_array_equal(row[3:], x[[i - 1, i - 2, i - 3, i - 4], 0])
    z2 = np.vstack([lay.regressors(np.zeros((0, 2)), x[:3]), lay.regressors(x[:3], x[3:])])
    np.testing.assert_array_equal(z, z2)


def test_forgetting_weights_and_effective_samples():
    """eq. (44)-(45): S/W is the exponentially weighted mean, gamma_k = 1/W_k."""
    z = np.random.default_rng(1).standard_normal((50, 3))
    lam = 0.9
    S, W, W2 = cc.accumulate(np.zeros((3, 3)), 0.0, 0.0, z[:20], lam)
    S, W, W2 = cc.accumulate(S, W, W2, z[20:], lam)
    w = lam ** np.arange(49, -1, -1)
    np.testing.assert_allclose(S, (z * w[:, None]).T @ z, rtol=1e-13)
    assert math.isclose(W, w.sum(), rel_tol=1e-13)
    assert math.isclose(W * W / W2, w.sum() ** 2 / (w * w).sum(), rel_tol=1e-13)


def test_default_instrument_length_and_validation():
    est = estimators.create("frisch-coloured", na=3, nb=2)
    assert est.config.l == 4
    with pytest.raises(estimators.ConfigError) as info:
        estimators.create("rfs-coloured", na=3, nb=2, l=3)
    assert info.value.param == "l"


# --------------------------------------------------------------------- step 1
def test_v_derivatives_match_finite_differences():
    """V' (Appendix A) and V'' (Appendix B, F' with the corrected sign) vs differences."""
    est = estimators.create("frisch-coloured", **CFG)
    est.update(coloured_rows(3000, np.random.default_rng(11)))
    bl = cc.blocks(est.S, est.W, est.lay)
    jbar = est.lay.jbar()
    h = 1e-5
    for s in (0.2, 0.6, 1.0):
        ev = cc.v_eval(bl, s, jbar)
        up, dn = cc.v_eval(bl, s + h, jbar), cc.v_eval(bl, s - h, jbar)
        fd1 = (up.V - dn.V) / (2 * h)
        fd2 = (up.dV - dn.dV) / (2 * h)
        assert abs(ev.dV - fd1) <= 1e-6 * max(abs(ev.dV), 1e-8) + 1e-12, (s, ev.dV, fd1)
        assert abs(ev.d2V - fd2) <= 1e-6 * abs(ev.d2V) + 1e-12, (s, ev.d2V, fd2)
        # eq. (34): theta is the least-squares solution of eq. (33) at this sigma
        G = bl.Sdp - s * jbar
        np.testing.assert_allclose(ev.theta, np.linalg.lstsq(G, bl.xi, rcond=None)[0],
                                   rtol=1e-9)


def test_offline_paper_example_unbiased(offline_mc):
    """Mean of a1, b1, sigma_u within 2 standard errors of eq. (61) over 400 runs."""
    assert all(o["ready"] and o["identifiable"] for o in offline_mc)
    theta = np.array([o["theta"] for o in offline_mc])
    sigma = np.array([o["sigma_u"] for o in offline_mc])
    for est, true in ((theta[:, 0], -0.8), (theta[:, 1], 2.0), (sigma, TRUE_SIGMA)):
        se = est.std(ddof=1) / math.sqrt(RUNS)
        assert abs(est.mean() - true) < 2 * se, (est.mean(), true, se)
    # l = na + 1: eq. (28) is square, the global minimum has V_k = 0 (paper §3.2.1)
    assert max(o["V_rel"] for o in offline_mc) < 1e-12
    assert all(0.0 < o["sigma_u"] < o["sigma_u_max"] for o in offline_mc)


def test_offline_rho_y_within_its_wide_spread(offline_mc):
    rho = np.array([o["rho_y"] for o in offline_mc if o["rho_y"] is not None])
    assert rho.shape[0] >= RUNS - 2
    spread = rho.std(axis=0, ddof=1)
    se = spread / math.sqrt(rho.shape[0])
    assert np.all(np.abs(rho.mean(axis=0) - true_rho(1)) < 2 * se), (rho.mean(0), se)
    # the paper's warning: Step 2 is far less accurate than Step 1
    theta_spread = np.array([o["theta"] for o in offline_mc]).std(axis=0, ddof=1)
    assert spread.min() > 3 * theta_spread[0]
    # Step 2 found an exact root of J_k (eq. 42-43) in most runs; the others are flagged
    exact = [o for o in offline_mc if "rho_y_no_root" not in o["flags"]]
    assert len(exact) >= 0.9 * RUNS
    assert max(abs(o["J_k"]) for o in exact) < 1e-9
    assert all(abs(o["J_k"]) > 0 for o in offline_mc if o not in exact)


def test_standard_errors_match_the_monte_carlo_spread(offline_mc):
    """The diagnostic's se(sigma_u), se(theta) agree with the spread over runs."""
    sigma = np.array([o["sigma_u"] for o in offline_mc])
    theta = np.array([o["theta"] for o in offline_mc])
    se_sigma = np.mean([o["se_sigma_u"] for o in offline_mc])
    se_theta = np.mean([o["se_theta"] for o in offline_mc], axis=0)
    # a 400-run standard deviation is itself uncertain by ~3.5 %; the se is first-order
    # (serial correlation neglected): allow 0.8 .. 1.25
    ratio = np.concatenate([[se_sigma / sigma.std(ddof=1)], se_theta / theta.std(axis=0, ddof=1)])
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio


def test_white_input_is_reported_not_identifiable(white_mc):
    """White u0, na = nb = 1: only b1 (var u - sigma_u) is fixed -> identifiable: false."""
    for o in white_mc:
        assert o["ready"] is True and o["identifiable"] is False
        assert o["theta"] is None and o["sigma_u"] is None and o["rho_y"] is None
        assert "sigma_u is not determined" in o["identifiability_reason"]
        assert "not_identifiable" in o["flags"]
        assert o["se_sigma_u"] > 0.25 * o["sigma_u_max"]


def test_degenerate_data_is_not_ready_and_finite():
    for kind in ("frisch-coloured", "rfs-coloured"):
        est = estimators.create(kind, **CFG)
        est.update(np.zeros((100, 2)))
        out = est.estimate()
        assert out["ready"] is False and out["reason"] and out["identifiable"] is False


def test_forgetting_tracks_a_parameter_change():
    """lambda = 0.999: after b1 jumps 2 -> 1 the estimate follows within 3 of its se."""
    rng = np.random.default_rng(21)
    first = coloured_rows(4000, rng)
    u0 = signal.lfilter([1.0], [1.0, -0.5], math.sqrt(0.75) * rng.standard_normal(8500))
    y0 = signal.lfilter([0.0, 1.0], [1.0, -0.8], u0)
    yn = signal.lfilter([1.0], [1.0, -0.7], rng.standard_normal(8500))
    second = np.column_stack([u0 + rng.standard_normal(8500), y0 + yn])[500:]
    out = _offline(np.vstack([first, second]), forgetting=0.999)
    assert out["identifiable"], out
    assert abs(out["n_eff"] - 1999.0) < 5.0   # (1 + lambda) / (1 - lambda)
    assert abs(out["theta"][1] - 1.0) < 3 * out["se_theta"][1], out
    assert abs(out["theta"][0] + 0.8) < 3 * out["se_theta"][0], out


# ----------------------------------------------------------------- recursive
def test_recursive_coincides_with_offline_at_k_10000(rfs_pairs):
    """Paper §5: the recursive estimates coincide with the offline ones after 10 000 steps.

    Measured on these seeds: |theta_rfs - theta_off| <= 0.011 se(theta),
    |sigma_rfs - sigma_off| <= 4e-5 se(sigma), |rho_rfs - rho_off| <= 0.013
    (rho_y's own spread over runs is 0.75).
    """
    for rfs, off in rfs_pairs:
        assert rfs["identifiable"] and off["identifiable"]
        se_t = np.array(off["se_theta"])
        assert np.all(np.abs(np.array(rfs["theta"]) - off["theta"]) < 0.03 * se_t)
        assert abs(rfs["sigma_u"] - off["sigma_u"]) < 0.01 * off["se_sigma_u"]
        assert np.all(np.abs(np.array(rfs["rho_y"]) - off["rho_y"]) < 0.03)
        assert abs(rfs["J_k"]) < 1e-3 and rfs["V_rel"] < 1e-6


def test_uncompensated_riv_is_biased_compensated_is_not(rfs_pairs):
    """Figure 2: theta_IV (eq. 49) is off by many standard errors, theta (eq. 55) is not."""
    for rfs, off in rfs_pairs:
        se_t = np.array(off["se_theta"])
        z_iv = (np.array(rfs["theta_iv"]) - TRUE_THETA) / se_t
        z_fs = (np.array(rfs["theta"]) - TRUE_THETA) / se_t
        assert np.all(np.abs(z_iv) > 5), z_iv
        assert np.all(np.abs(z_fs) < 3), z_fs
    bias_iv = np.mean([r["theta_iv"] for r, _ in rfs_pairs], axis=0) - TRUE_THETA
    assert bias_iv[1] < -0.8  # b1 of RIV ~ 0.86 instead of 2 (sigma_u / var u attenuation)


def test_recursive_white_input_not_identifiable():
    out = _rfs(coloured_rows(N, np.random.default_rng(4000), white_input=True))
    assert out["ready"] is True and out["identifiable"] is False
    assert out["theta"] is None and out["sigma_u"] is None
    assert out["theta_iv"] is not None   # the uncompensated IV is still served


def test_huge_rows_are_rejected_without_state_change():
    for kind in ("frisch-coloured", "rfs-coloured"):
        est = estimators.create(kind, **CFG)
        est.update(coloured_rows(50, np.random.default_rng(9)))
        before = est.estimate()
        with pytest.raises(estimators.RowsError) as info:
            est.update(np.array([[1e120, 0.0], [0.0, 1.0]]))
        assert info.value.code == "degenerate"
        assert est.estimate() == before


@pytest.mark.parametrize("case", ["independent", "u_constant", "y_zero", "tiny", "large"])
def test_pathological_streams_stay_finite(case):
    """Data outside the model never raise and never serve non-finite numbers."""
    rng = np.random.default_rng(31)
    rows = {
        "independent": rng.standard_normal((600, 2)),
        "u_constant": np.column_stack([np.ones(600), rng.standard_normal(600)]),
        "y_zero": np.column_stack([rng.standard_normal(600), np.zeros(600)]),
        "tiny": 1e-8 * coloured_rows(600, rng),
        "large": 1e8 * coloured_rows(600, rng),
    }[case]
    for kind in ("frisch-coloured", "rfs-coloured"):
        est = estimators.create(kind, **CFG)
        est.update(rows)
        out = est.estimate()
        assert not [f for f in out.get("flags", []) if f.startswith("non_finite")], out
        if out["identifiable"]:
            assert out["ready"] and out["theta"] is not None


@pytest.mark.parametrize("kind", ["frisch-coloured", "rfs-coloured"])
def test_units_change_transforms_the_estimate(kind):
    """u -> 1e-3 u, y -> 1e4 y: a unchanged, b x 1e7, sigma_u x 1e-6, rho_y x 1e8."""
    rows = coloured_rows(1500, np.random.default_rng(17))
    ref = estimators.create(kind, **CFG)
    ref.update(rows)
    scaled = estimators.create(kind, **CFG)
    scaled.update(rows * np.array([1e-3, 1e4]))
    a, b = ref.estimate(), scaled.estimate()
    assert a["identifiable"] and b["identifiable"]
    np.testing.assert_allclose(b["theta"], np.array(a["theta"]) * [1.0, 1e7], rtol=1e-7)
    assert math.isclose(b["sigma_u"], a["sigma_u"] * 1e-6, rel_tol=1e-7)
    np.testing.assert_allclose(b["rho_y"], np.array(a["rho_y"]) * 1e8, rtol=1e-6)
