"""rfs: the gradient-based recursive Frisch scheme against the exact scheme (RFS paper §5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from frisch import estimators
from frisch.estimators.dynamic import Blocks, FrischProblem, arx_rows, yw_gradient, yw_path
from frisch.estimators.dynamic._rls import PSD_EVERY


@pytest.fixture(scope="module")
def paper_runs():
    """Two realisations of eq. 51 (5000 samples) with the exact scheme's path."""
    out = []
    for seed in (0, 1):
        rows = arx_rows(5000, np.random.default_rng(seed))
        est = estimators.create("rfs", na=2, nb=2)
        regs = est.regressors(rows)
        start = est.config.n_init - 1
        su, sy, _ = yw_path(regs, 2, 2, start)
        lag = est.layout.L
        out.append((rows, np.r_[np.zeros(lag), su], np.r_[np.zeros(lag), sy]))
    return out


def _gaps(rows, su_rows, sy_rows, **cfg):
    """|sigma_y^RFS - sigma_y^exact| over samples 401..500 and 4501..5000, same sigma_u."""
    est = estimators.create("rfs", na=2, nb=2, **cfg)
    gaps = {500: [], 5000: []}
    pos = 0
    for stop, key in ((400, None), (500, 500), (4500, None), (5000, 5000)):
        if key is None:
            est.update_with_sigma_u(rows[pos:stop], su_rows[pos:stop])
        else:
            for k in range(pos, stop):
                est.update_with_sigma_u(rows[k:k + 1], su_rows[k:k + 1])
                out = est.estimate()
                assert out["sigma_u"] == su_rows[k]
                gaps[key].append(abs(out["sigma_y"] - sy_rows[k]))
        pos = stop
    return float(np.median(gaps[500])), float(np.median(gaps[5000]))


def test_sigma_y_tracking_with_the_exact_sigma_u(paper_runs):
    """§5: 'after 500 recursion steps ... approximately 3e-4 while it decreases to 3e-7 after
    5000'. One CG iteration per sample tracks lambda_min(A_k) to within ten times those
    figures; two iterations (still fixed work) reach them."""
    for rows, su, sy in paper_runs:
        g500, g5000 = _gaps(rows, su, sy)
        assert g500 < 3e-3 and g5000 < 3e-6, (g500, g5000)
        assert g5000 < g500 / 10
    g500, g5000 = _gaps(*paper_runs[0], cg_iterations=2)
    assert g500 < 1e-3 and g5000 < 1e-6, (g500, g5000)
    # the paper's own step size (eq. 41) tracks too, a little less closely
    g500, g5000 = _gaps(*paper_runs[1], cg_step="paper")
    assert g500 < 3e-3 and g5000 < 3e-5, (g500, g5000)


@pytest.mark.slow
def test_rfs_converges_to_the_rafs_neighbourhood():
    runs, n = 6, 4000
    rng = np.random.default_rng(99)
    diff, exact = [], []
    for run in range(runs):
        rows = arx_rows(n, rng)
        # the last two runs with the paper's constant step mu_u = 0.05 (section 5)
        cfg = {"step_rule": "constant", "mu_u": 0.05} if run >= runs - 2 else {}
        rfs = estimators.create("rfs", na=2, nb=2, **cfg)
        for chunk in np.array_split(rows, 40):
            rfs.update(chunk)
            out = rfs.estimate()
            if out["ready"]:
                # Remark 6: the projection keeps both variances admissible at every step
                assert 0.0 <= out["sigma_u"] <= out["sigma_u_max"]
                assert 0.0 <= out["sigma_y"] <= out["sigma_y_max"]
        ref = estimators.create("frisch-dynamic", na=2, nb=2)
        ref.update(rows)
        ro = ref.estimate()
        exact.append(np.r_[ro["theta"], ro["sigma_y"], ro["sigma_u"]])
        diff.append(np.r_[out["theta"], out["sigma_y"], out["sigma_u"]] - exact[-1])
        # the tracked bounds (eq. 50a, 50b) match the exact ones
        assert math.isclose(out["sigma_u_max"], ro["sigma_u_max"], rel_tol=1e-4)
        assert math.isclose(out["sigma_y_max"], ro["sigma_y_max"], rel_tol=1e-4)
    diff, exact = np.array(diff), np.array(exact)
    spread = exact.std(axis=0, ddof=1)
    # the RFS-RAFS difference is a small fraction of the estimator's own spread
    assert np.all(np.abs(diff).max(axis=0) < 0.3 * spread), (np.abs(diff).max(axis=0), spread)


def test_no_decomposition_or_inverse_per_sample(monkeypatch):
    """P1: after the initialisation, no eigen-decomposition, inverse or solve per sample.

    The one exception is the safeguard of eq. 36c (``_rls.psd_repaired``): one
    ``eigvalsh`` of ``P`` every ``PSD_EVERY`` samples of the stream, O(p^3 /
    PSD_EVERY) a sample, and nothing more while ``P`` stays semi-definite.
    """
    rows = arx_rows(600, np.random.default_rng(3))
    est = estimators.create("rfs", na=2, nb=2)
    est.update(rows[:100])
    assert est.estimate()["ready"]
    checks = []

    def forbidden(*args, **kwargs):
        raise AssertionError("decomposition called inside the recursion")

    def counted(a, *args, **kwargs):
        checks.append(a.shape)
        return real_eigvalsh(a, *args, **kwargs)

    real_eigvalsh = np.linalg.eigvalsh
    for mod in (np.linalg, scipy.linalg):
        for name in ("eigh", "eigvalsh", "eig", "inv", "solve", "svd", "cholesky", "lstsq"):
            if hasattr(mod, name):
                monkeypatch.setattr(mod, name, forbidden)
    monkeypatch.setattr(np.linalg, "eigvalsh", counted)
    first = est.core.count
    est.update(rows[100:])
    last = est.core.count                    # regressor rows: one per sample after the lags
    assert len(checks) == last // PSD_EVERY - first // PSD_EVERY > 0
    assert set(checks) == {(4, 4)}
    monkeypatch.setattr(np.linalg, "eigvalsh", forbidden)
    assert est.estimate()["samples"] == 600


@pytest.mark.parametrize("kind", ["rfs", "rls"])
def test_single_rows_equal_one_batch_bit_for_bit(kind):
    rows = arx_rows(300, np.random.default_rng(8))
    one = estimators.create(kind, na=2, nb=2)
    one.update(rows)
    many = estimators.create(kind, na=2, nb=2)
    for r in rows:
        many.update(r[None, :])
    a, b = one.state()["data"], many.state()["data"]
    for key in a["core"]:
        va, vb = a["core"][key], b["core"][key]
        if isinstance(va, np.ndarray):
            assert va.tobytes() == vb.tobytes(), key
        else:
            assert va == vb, key
    assert one.estimate() == many.estimate()


def test_eq_47c_and_the_gradient_44():
    """d sigma_y / d sigma_u along S(Sigma) is -b^T b / (1 + a^T a) (abar including its 1)."""
    rows = arx_rows(3000, np.random.default_rng(21))
    est = estimators.create("rfs", na=2, nb=2)
    est.update(rows)
    sbar, szp = est.core.sbar, est.core.szp
    prob = FrischProblem(Blocks(sbar=sbar, szp=szp), 2, 2, 1)
    for frac in (0.2, 0.5, 0.8):
        su = frac * float(prob.sigma_u_max[0])
        h = 1e-6 * su
        pts = prob.points(np.array([[su - h], [su], [su + h]]), eq16b=True)
        a, b = pts["theta"][1, :2], pts["theta"][1, 2:]
        slope = (pts["sigma_y"][2] - pts["sigma_y"][0]) / (2 * h)
        assert math.isclose(slope, -(b @ b) / (1 + a @ a), rel_tol=1e-5)
        assert not math.isclose(slope, -(b @ b) / (a @ a), rel_tol=1e-2)
        cost = prob.cost("yule-walker", pts)
        numeric = (cost[2] - cost[0]) / (2 * h)
        analytic = yw_gradient(sbar, szp, pts["theta"][1], float(pts["sigma_y"][1]), su, 2, 2)
        assert math.isclose(analytic, numeric, rel_tol=1e-5, abs_tol=1e-9)


def test_not_ready_then_constant_input_then_recovery():
    est = estimators.create("rfs", na=2, nb=2)
    est.update(arx_rows(10, np.random.default_rng(1)))
    out = est.estimate()
    assert out["ready"] is False and "rows" in out["reason"] and out["theta"] is None
    const = estimators.create("rfs", na=2, nb=2)
    rng = np.random.default_rng(2)
    const.update(np.column_stack([np.ones(200), rng.standard_normal(200)]))
    out = const.estimate()
    assert out["ready"] is False and "singular_covariance" in out["flags"]
    const.update(arx_rows(800, rng))
    out = const.estimate()
    assert out["ready"] is True
    assert all(math.isfinite(v) for v in out["theta"])


def test_forgetting_follows_a_parameter_change():
    """eq. 24-26 with lambda < 1: the estimate moves to the new system after a change."""
    rng = np.random.default_rng(31)
    before = arx_rows(3000, rng, a=(-1.5, 0.7), b=(1.0, 0.5), sigma_y=1.0, sigma_u=0.2)
    after = arx_rows(6000, rng, a=(-1.2, 0.5), b=(1.0, 0.5), sigma_y=1.0, sigma_u=0.2)
    est = estimators.create("rfs", na=2, nb=2, forgetting=0.998, mu_u=0.02)
    est.update(before)
    assert abs(est.estimate()["theta"][0] + 1.5) < 0.1
    est.update(after)
    out = est.estimate()
    assert abs(out["theta"][0] + 1.2) < 0.1 and abs(out["theta"][1] - 0.5) < 0.1, out
