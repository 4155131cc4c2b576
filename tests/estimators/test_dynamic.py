"""rls, frisch-dynamic and rafs: the RFS paper's example (eq. 51) and Part II's criteria.

Monte Carlo tolerances are standard errors (spread / sqrt(runs)) of the runs
themselves; seeds are fixed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from frisch import estimators
from frisch.estimators.dynamic import (
    PAPER_A,
    PAPER_B,
    FrischProblem,
    Layout,
    WindowMoments,
    arx_rows,
    extract_blocks,
)

TRUE = np.r_[PAPER_A, PAPER_B]          # eq. 51: theta
TRUE_SY, TRUE_SU = 4.0, 1.0             # eq. 51: sigma_y, sigma_u


def _direct_regressors(rows: np.ndarray, na: int, nb: int, n_zeta: int):
    """phibar (eq. 6d) and zeta (eq. 21) built literally, one time step at a time."""
    u, y = rows[:, 0], rows[:, 1]
    first = nb + n_zeta
    phib, zeta = [], []
    for k in range(first, len(y)):
        phib.append([-y[k - i] for i in range(na + 1)] + [u[k - j] for j in range(1, nb + 1)])
        zeta.append([u[k - nb - n_zeta + j] for j in range(n_zeta)])
    return np.array(phib), np.array(zeta)


def test_covariances_match_eq_14_and_20():
    rows = arx_rows(700, np.random.default_rng(11))
    na = nb = 2
    n_zeta = 5
    phib, zeta = _direct_regressors(rows, na, nb, n_zeta)
    sbar = phib.T @ phib / len(phib)                                         # eq. 14
    szp = zeta.T @ phib / len(phib)                                          # eq. 20
    lay = Layout(na, nb, 1, nb + n_zeta)
    wm = WindowMoments(lay, 1.0)
    wm.update(rows)
    sw, weight = wm.current()
    blocks = extract_blocks(sw, lay, "yule-walker", n_zeta, 1)
    assert weight == len(phib)
    np.testing.assert_allclose(blocks.sbar, sbar, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(blocks.szp, szp, rtol=1e-12, atol=1e-12)


def test_forgetting_matches_recursion_25_26():
    """Sigma^k = Sigma^{k-1} + gamma_k (w w^T - Sigma^{k-1}), gamma_k by eq. 26."""
    rows = arx_rows(600, np.random.default_rng(12))
    lam = 0.97
    lay = Layout(2, 2, 1, 3)
    wins = lay.windows(rows)
    sig = np.zeros((lay.d, lay.d))
    gamma = None
    for w in wins:
        gamma = 1.0 if gamma is None else gamma / (lam + gamma)
        sig = sig + gamma * (np.outer(w, w) - sig)
    wm = WindowMoments(lay, lam)
    for chunk in np.array_split(rows, [5, 300, 301, 555]):
        wm.update(chunk)
    got, weight = wm.current()
    np.testing.assert_allclose(got, sig, rtol=1e-11, atol=1e-12)
    assert math.isclose(1.0 / weight, gamma, rel_tol=1e-12)


def test_rls_is_ridge_least_squares():
    """lambda = 1: eq. 36 gives the LS estimate of eq. 29 with the prior's ridge 1/p0."""
    rows = arx_rows(400, np.random.default_rng(13))
    est = estimators.create("rls", na=2, nb=2, p0=100.0)
    est.update(rows)
    u, y = rows[:, 0], rows[:, 1]
    phi = np.array([[-y[k - 1], -y[k - 2], u[k - 1], u[k - 2]] for k in range(2, len(y))])
    target = y[2:]
    ridge = np.eye(4) * (phi[0] @ phi[0] / 4) / 100.0      # prior (s^2 / p0) I
    theta = np.linalg.solve(ridge + phi.T @ phi, phi.T @ target)
    out = est.estimate()
    np.testing.assert_allclose(out["theta"], theta, rtol=1e-10, atol=1e-12)
    resid = target - phi @ theta
    loss = resid @ resid + theta @ ridge @ theta
    assert math.isclose(out["residual_variance"], loss / (len(target) - 4), rel_tol=1e-9)
    cov = np.array(out["covariance"])
    np.testing.assert_allclose(cov, out["residual_variance"] * np.linalg.inv(ridge + phi.T @ phi),
                               rtol=1e-8)


def test_rls_with_forgetting_is_weighted_least_squares():
    rows = arx_rows(300, np.random.default_rng(14))
    lam, p0 = 0.95, 1e3
    est = estimators.create("rls", na=2, nb=2, forgetting=lam, p0=p0)
    est.update(rows)
    u, y = rows[:, 0], rows[:, 1]
    phi = np.array([[-y[k - 1], -y[k - 2], u[k - 1], u[k - 2]] for k in range(2, len(y))])
    n = len(phi)
    w = lam ** np.arange(n - 1, -1, -1)
    prior = lam ** n * (phi[0] @ phi[0] / 4) / p0
    theta = np.linalg.solve(prior * np.eye(4) + (phi * w[:, None]).T @ phi,
                            (phi * w[:, None]).T @ y[2:])
    np.testing.assert_allclose(est.estimate()["theta"], theta, rtol=1e-9, atol=1e-12)


def test_rafs_at_500_equals_offline_frisch():
    """RFS paper section 5: RAFS 'yields identical estimates as its offline counterpart'."""
    rows = arx_rows(500, np.random.default_rng(51))
    offline = estimators.create("frisch-dynamic", na=2, nb=2)
    offline.update(rows)
    rafs = estimators.create("rafs", na=2, nb=2)
    for r in rows:                       # every step solved, as in the paper
        rafs.update(r[None, :])
    a, b = offline.estimate(), rafs.estimate()
    assert a["ready"] and b["ready"] and b["solved_at"] == 500
    np.testing.assert_allclose(b["theta"], a["theta"], rtol=0, atol=1e-8)
    assert abs(a["sigma_y"] - b["sigma_y"]) <= 1e-8
    assert abs(a["sigma_u"] - b["sigma_u"]) <= 1e-8
    # and the solution does satisfy eq. 15: Sigma - Dbar singular and >= 0
    sol = offline.solution()
    lay = offline.layout
    sw, _ = offline.moments.current()
    blocks = extract_blocks(sw, lay, "yule-walker", 5, 1)
    dbar = np.diag([sol["sigma_y"]] * 3 + [float(sol["sigma_u"][0])] * 2)
    ev = np.linalg.eigvalsh(blocks.sbar - dbar)
    assert abs(ev[0]) < 1e-9 * ev[-1] and ev[1] > 0
    tbar = np.r_[1.0, sol["theta"]]
    assert np.linalg.norm((blocks.sbar - dbar) @ tbar) < 1e-9 * np.linalg.norm(blocks.sbar)


def test_rafs_every_kth_step():
    rows = arx_rows(230, np.random.default_rng(52))
    rafs = estimators.create("rafs", na=2, nb=2, solve_every=50)
    rafs.update(rows)
    out = rafs.estimate()
    assert out["solved_at"] == 200
    offline = estimators.create("frisch-dynamic", na=2, nb=2)
    offline.update(rows[:200])
    np.testing.assert_allclose(out["theta"], offline.estimate()["theta"], rtol=0, atol=1e-12)


def _mc_rows(runs: int, n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [arx_rows(n, rng) for _ in range(runs)]


@pytest.mark.slow
def test_monte_carlo_paper_example_yw_unbiased_rls_biased():
    runs, n = 50, 5000
    data = _mc_rows(runs, n, 2024)
    frisch = []
    for rows in data:
        est = estimators.create("frisch-dynamic", na=2, nb=2)
        est.update(rows)
        out = est.estimate()
        assert out["ready"]
        frisch.append(np.r_[out["theta"], out["sigma_y"], out["sigma_u"]])
    frisch = np.array(frisch)
    truth = np.r_[TRUE, TRUE_SY, TRUE_SU]
    se = frisch.std(axis=0, ddof=1) / math.sqrt(runs)
    z = (frisch.mean(axis=0) - truth) / se
    assert np.all(np.abs(z) < 2.0), z
    # rls on the first 10 runs: visibly biased (a1 about -0.70 instead of -1.5)
    ls = []
    for rows in data[:10]:
        est = estimators.create("rls", na=2, nb=2)
        est.update(rows)
        ls.append(est.estimate()["theta"])
    ls = np.array(ls)
    ls_se = ls.std(axis=0, ddof=1) / math.sqrt(len(ls))
    assert abs(ls.mean(axis=0)[0] - (-0.70)) < 0.05
    assert np.all(np.abs(ls.mean(axis=0) - TRUE) > 10 * ls_se)
    assert abs(ls.mean(axis=0)[0] - TRUE[0]) > 10 * se[0] * math.sqrt(runs)  # > 10 spreads


# Guidorzi, Diversi, Soverini Part II, Example 1 (a third-order system):
# y(t+3) = 0.4 y(t+2) - 0.3 y(t+1) - 0.1 y(t) + 0.2 u(t+2) - 0.38 u(t+1) + 0.58 u(t)
EX1_A = (-0.4, 0.3, 0.1)
EX1_B = (0.2, -0.38, 0.58)
EX1_S = 0.05


@pytest.mark.slow
@pytest.mark.parametrize("criterion", ["yule-walker", "covariance-matching", "shifted-relation"])
def test_third_order_system_each_criterion(criterion):
    runs, n = 40, 4000
    rng = np.random.default_rng(303)
    res = []
    for _ in range(runs):
        rows = arx_rows(n, rng, a=EX1_A, b=EX1_B, sigma_u=EX1_S, sigma_y=EX1_S)
        est = estimators.create("frisch-dynamic", na=3, nb=3, criterion=criterion)
        est.update(rows)
        out = est.estimate()
        assert out["ready"], out
        res.append(np.r_[out["theta"], out["sigma_y"], out["sigma_u"]])
    res = np.array(res)
    truth = np.r_[EX1_A, EX1_B, EX1_S, EX1_S]
    spread = res.std(axis=0, ddof=1)
    z = (res.mean(axis=0) - truth) / (spread / math.sqrt(runs))
    assert np.all(np.abs(z) < 3.0), (criterion, z)


def test_admissible_curve_theorem_1_and_2():
    rows = arx_rows(2000, np.random.default_rng(61))
    est = estimators.create("frisch-dynamic", na=2, nb=2, curve_points=9)
    est.update(rows)
    out = est.estimate()
    cu, cy = np.array(out["curve"]["sigma_u"]), np.array(out["curve"]["sigma_y"])
    assert cu[0] == 0 and math.isclose(cu[-1], out["sigma_u_max"], rel_tol=1e-12)
    assert math.isclose(cy[0], out["sigma_y_max"], rel_tol=1e-9)
    assert cy[-1] < 1e-9 * cy[0]
    assert np.all(np.diff(cy) < 0)
    # convex with the concavity facing the origin: sigma_y(sigma_u) is concave
    assert np.all(np.diff(cy, 2) <= 1e-12)
    assert 0 <= out["sigma_u"] <= out["sigma_u_max"]
    # Theorem 2: the curve of the one-lag-larger Sigma lies under or on S(Sigma)
    sr = estimators.create("frisch-dynamic", na=2, nb=2, criterion="shifted-relation")
    sr.update(rows)
    sw, _ = sr.moments.current()
    blocks = extract_blocks(sw, sr.layout, "shifted-relation", 5, 1)
    s1 = blocks.sbar1
    for su, sy in zip(cu[1:-1], cy[1:-1], strict=True):
        d1 = np.diag([sy] * 4 + [su] * 3)
        assert np.linalg.eigvalsh(s1 - d1)[0] <= 1e-10


def test_cost_is_minimal_on_the_curve():
    rows = arx_rows(1500, np.random.default_rng(62))
    for criterion in ("yule-walker", "covariance-matching", "shifted-relation"):
        est = estimators.create("frisch-dynamic", na=2, nb=2, criterion=criterion)
        est.update(rows)
        sol = est.solution()
        sw, _ = est.moments.current()
        prob = FrischProblem(extract_blocks(sw, est.layout, criterion, 5, 4), 2, 2, 1)
        dense = np.linspace(0, 1, 401)[:, None]
        costs, _ = prob.evaluate(criterion, dense)
        assert sol["cost"] <= costs.min() * (1 + 1e-9) + 1e-15, criterion
        assert np.all(costs >= 0)


def test_too_few_rows_is_not_ready_and_finite():
    for kind in ("rls", "frisch-dynamic", "rafs"):
        est = estimators.create(kind, na=2, nb=2)
        est.update(arx_rows(3, np.random.default_rng(1)))
        out = est.estimate()
        assert out["ready"] is False and "rows" in out["reason"], out
        assert out["theta"] is None


def test_constant_input_gives_a_diagnostic():
    rng = np.random.default_rng(5)
    rows = np.column_stack([np.full(300, 2.0), rng.standard_normal(300)])
    for kind in ("rls", "frisch-dynamic", "rafs"):
        est = estimators.create(kind, na=2, nb=2)
        est.update(rows)
        out = est.estimate()
        assert out["ready"] is False, (kind, out)
        assert "singular_covariance" in out["flags"], (kind, out)
        assert not [f for f in out["flags"] if f.startswith("non_finite")]
        # the session keeps working once the input excites the system
        est.update(arx_rows(600, rng))
        assert est.estimate()["ready"] is True, kind


def population_sw(lay: Layout, a, bs, su, sy, s0: float = 1.0, n_imp: int = 3000):
    """Exact Sigma_w of the window vector for white inputs of variance s0 (A4-A6)."""
    from scipy.signal import lfilter

    imp = np.r_[1.0, np.zeros(n_imp - 1)]
    hs = [lfilter(np.r_[0.0, b], np.r_[1.0, a], imp) for b in bs]
    sw = np.zeros((lay.d, lay.d))
    for i in range(lay.L + 1):
        for j in range(lay.L + 1):
            lag = abs(i - j)
            sw[lay.y(i), lay.y(j)] = sum(s0 * h[:n_imp - lag] @ h[lag:] for h in hs) \
                + (sy if i == j else 0.0)
            for k, h in enumerate(hs):
                v = s0 * h[j - i] if j >= i else 0.0      # E[y_{t-i} u_{t-j}]
                sw[lay.y(i), lay.u(k, j)] = sw[lay.u(k, j), lay.y(i)] = v
                if i == j:
                    sw[lay.u(k, i), lay.u(k, j)] = s0 + su[k]
    return sw


@pytest.mark.parametrize("criterion", ["yule-walker", "covariance-matching", "shifted-relation"])
@pytest.mark.parametrize("m", [1, 2])
def test_population_covariances_give_the_true_system(criterion, m):
    """Theorem 1: P* lies on S(Sigma) and each criterion vanishes there (eq. 19, 22, 36)."""
    from frisch.estimators.dynamic import solve_blocks, window_lags

    bs = [PAPER_B] if m == 1 else [PAPER_B, (1.5, -1.2)]
    su = [TRUE_SU] if m == 1 else [0.3, 0.3]
    sy = TRUE_SY if m == 1 else 1.0
    lay = Layout(2, 2, m, window_lags(2, 2, 5, criterion, 4))
    sw = population_sw(lay, PAPER_A, bs, su, sy)
    sol = solve_blocks(extract_blocks(sw, lay, criterion, 5, 4), 2, 2, m, criterion)
    tol = 1e-4 if (m, criterion) == (2, "shifted-relation") else 1e-6
    np.testing.assert_allclose(sol["theta"], np.r_[PAPER_A, np.ravel(bs)], atol=tol)
    assert abs(sol["sigma_y"] - sy) < 10 * tol
    np.testing.assert_allclose(sol["sigma_u"], su, atol=10 * tol)
    assert sol["cost"] < 1e-8


@pytest.mark.slow
def test_miso_two_inputs():
    """Part II, "Multivariable Frisch identification": two inputs, one noise variance each."""
    b = [(1.0, 0.5), (1.5, -1.2)]
    su = [0.3, 0.3]
    runs, n = 16, 5000
    rng = np.random.default_rng(77)
    res = []
    for _ in range(runs):
        rows = arx_rows(n, rng, a=PAPER_A, b=b, sigma_u=su, sigma_y=1.0)
        est = estimators.create("frisch-dynamic", na=2, nb=2, n_inputs=2)
        est.update(rows)
        out = est.estimate()
        assert out["ready"], out
        assert len(out["sigma_u"]) == 2 and len(out["sigma_u_max"]) == 2
        assert all(0 <= s <= smax for s, smax in zip(out["sigma_u"], out["sigma_u_max"],
                                                     strict=True))
        res.append(np.r_[out["theta"], out["sigma_y"], out["sigma_u"]])
    res = np.array(res)
    truth = np.r_[PAPER_A, b[0], b[1], 1.0, su]
    se = res.std(axis=0, ddof=1) / math.sqrt(runs)
    z = (res.mean(axis=0) - truth) / se
    assert np.all(np.abs(z) < 3.0), z
    # rafs with several inputs gives the same solution on the same data
    rafs = estimators.create("rafs", na=2, nb=2, n_inputs=2, solve_every=1000)
    rafs.update(rows)
    np.testing.assert_allclose(rafs.estimate()["theta"], out["theta"], atol=1e-10)
    # the rls estimate of the same data is biased far beyond that
    est = estimators.create("rls", na=2, nb=2, n_inputs=2)
    est.update(rows)
    assert abs(est.estimate()["theta"][0] - PAPER_A[0]) > 10 * se[0] * math.sqrt(runs)


def test_frisch_dynamic_solves_once_per_sample_count(monkeypatch):
    # a look at the inside: the module where FrischDynamic looks up solve_blocks
    import frisch.estimators.dynamic._kinds_frisch as dyn

    calls = []
    real = dyn.solve_blocks

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(dyn, "solve_blocks", counting)
    est = estimators.create("frisch-dynamic", na=2, nb=2)
    est.update(arx_rows(300, np.random.default_rng(2)))
    first = est.estimate()
    assert est.estimate() == first and est.estimate() == first
    assert len(calls) == 1
    est.update(arx_rows(10, np.random.default_rng(3)))
    est.estimate()
    assert len(calls) == 2
