"""Kind ``bbrf``: the bounding-box recursive Frisch scheme.

The paper's experiment (noise added analytically), exactness of block and
sliding windows against brute force, Maxcor rejection, empty intersections,
the robust intersection and expiry on real Gaussian noise, and the
conformance checks for every non-default mode.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from frisch import estimators, wire
from frisch.estimators.static import (
    bbrf_paper_rows,
    box_volume,
    frisch_set,
    paper_noise_variances,
    window_boxes,
)

ALPHA = np.array([1.5, 1.2])
PAPER = {"n": 3, "m": 20, "noise_cov": paper_noise_variances(3, 0.3)}


def _inside(out: dict, truth: np.ndarray = ALPHA) -> bool:
    lo, hi = np.array(out["lower"]), np.array(out["upper"])
    return bool(((lo <= truth) & (truth <= hi)).all())


def _block_covs(x: np.ndarray, m: int, noise=None, demean=False) -> np.ndarray:
    k = x.shape[0] // m
    w = x[: k * m].reshape(k, m, -1)
    if demean:
        w = w - w.mean(axis=1, keepdims=True)
    covs = np.matmul(np.swapaxes(w, 1, 2), w) / m
    return covs if noise is None else covs + np.diag(noise)


def _sliding_covs(x: np.ndarray, m: int, demean=False) -> np.ndarray:
    w = np.lib.stride_tricks.sliding_window_view(x, m, axis=0).transpose(0, 2, 1)
    if demean:
        w = w - w.mean(axis=1, keepdims=True)
    return np.matmul(np.swapaxes(w, 1, 2), w) / m


# --------------------------------------------------------------- the paper
def test_paper_experiment_box_contains_truth_and_shrinks():
    """BBRF Sec. IV: alpha = (1.5, 1.2), m = 20, delta = 0.3 added analytically.

    Every run: the box contains alpha after every window, its volume never
    increases (Theorem 3), and after 60 windows it is smaller than the total
    simplex of all the data (measured: first below after 15.5 windows on
    average, at most 51, over 30 runs; the paper says "about 10").
    """
    rng = np.random.default_rng(42)
    crossings = []
    for _ in range(12):
        est = estimators.create("bbrf", **PAPER)
        x = bbrf_paper_rows(20 * 100, rng, noise=False)
        volumes, crossed = [], None
        for k in range(100):
            est.update(x[20 * k: 20 * k + 20])
            out = est.estimate()
            assert out["ready"] and not out["empty"] and _inside(out), (k, out)
            volumes.append(out["box_volume"])
            if crossed is None and out["box_volume"] < out["total_simplex_volume"]:
                crossed = k + 1
        assert (np.diff(volumes) <= 0).all()
        assert out["windows"] + out["windows_rejected"] == 100
        assert out["windows_rejected"] <= 3                      # measured: 0.02 % of windows
        assert crossed is not None and crossed <= 60, crossed
        crossings.append(crossed)
        # the total simplex is the Frisch set of all rows + the known noise
        tot = frisch_set(x.T @ x / x.shape[0] + np.diag(PAPER["noise_cov"]), 2)
        assert out["total_simplex_volume"] == pytest.approx(tot.simplex_volume, rel=1e-9)
    assert np.median(crossings) <= 25


def test_box_is_intersection_of_window_boxes_by_brute_force(rng):
    x = bbrf_paper_rows(20 * 57 + 13, rng, noise=False)
    est = estimators.create("bbrf", **PAPER, reject_maxcor=False)
    for chunk in np.array_split(x, [5, 6, 300, 301, 777]):
        est.update(chunk)
    usable, _, lo, hi = window_boxes(_block_covs(x, 20, PAPER["noise_cov"]), 2)
    out = est.estimate()
    assert out["windows"] == 57 and out["pending_rows"] == 13 and usable.all()
    np.testing.assert_allclose(out["lower"], lo.max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(out["upper"], hi.min(axis=0), rtol=1e-12)
    np.testing.assert_allclose(out["center"], (lo.max(axis=0) + hi.min(axis=0)) / 2, rtol=1e-12)
    last = frisch_set(_block_covs(x, 20, PAPER["noise_cov"])[-1], 2)
    np.testing.assert_allclose(out["vertices"], last.vertices, rtol=1e-10)
    np.testing.assert_allclose(out["window_lower"], last.lower, rtol=1e-10)
    assert out["simplex_volume"] == pytest.approx(last.simplex_volume, rel=1e-10)


@pytest.mark.parametrize("demean,offset", [(False, 0.0), (True, 0.0), (True, 1e6)])
def test_sliding_windows_equal_exact_window_covariances(demean, offset):
    """Rank-one add/remove with periodic exact recompute: no drift, even with offsets."""
    rng = np.random.default_rng(8)
    m = 20
    x = bbrf_paper_rows(6000, rng) + offset
    est = estimators.create("bbrf", n=3, m=m, window="sliding", demean=demean,
                            reject_maxcor=False)
    got = []
    cuts = np.cumsum(rng.integers(1, 90, 200))
    for chunk in np.split(x, cuts[cuts < len(x)]):
        covs, _ = est._sliding_windows(est._window_state(), est.samples, chunk)
        got.append(covs)
        est.update(chunk)
    got = np.concatenate(got)
    ref = _sliding_covs(x, m, demean)
    assert got.shape == ref.shape == (6000 - m + 1, 3, 3)
    err = np.abs(got - ref).max(axis=(1, 2)) / np.abs(ref).max(axis=(1, 2))
    assert err.max() < 1e-12, err.max()
    usable, _, lo, hi = window_boxes(ref, 2)
    out = est.estimate()
    assert out["windows"] == usable.sum()
    np.testing.assert_allclose(out["lower"], lo[usable].max(axis=0), rtol=1e-9)
    np.testing.assert_allclose(out["upper"], hi[usable].min(axis=0), rtol=1e-9)


def test_demeaned_block_windows_remove_offsets(rng):
    x = bbrf_paper_rows(20 * 30, rng)
    plain = estimators.create("bbrf", n=3, m=20, demean=True)
    shifted = estimators.create("bbrf", n=3, m=20, demean=True)
    plain.update(x)
    shifted.update(x + np.array([5.0, -3.0, 1e4]))
    a, b = plain.estimate(), shifted.estimate()
    np.testing.assert_allclose(b["lower"], a["lower"], rtol=1e-6)
    np.testing.assert_allclose(b["upper"], a["upper"], rtol=1e-6)
    assert b["total_simplex_volume"] == pytest.approx(a["total_simplex_volume"], rel=1e-6)


# ------------------------------------------------------ rejection and empty
def test_maxcor_rejections_are_counted_and_left_out():
    """n = 5, m = 20, real noise: about half the windows fail Kalman's test."""
    rng = np.random.default_rng(5)
    x = bbrf_paper_rows(20 * 300, rng, n=5)
    usable, maxcor, lo, hi = window_boxes(_block_covs(x, 20), 4)
    est = estimators.create("bbrf", n=5, m=20)
    est.update(x)
    out = est.estimate()
    assert out["windows"] == maxcor.sum() and out["windows_rejected"] == (usable & ~maxcor).sum()
    assert 0.2 < out["windows_rejected"] / 300 < 0.8
    acc = usable & maxcor
    np.testing.assert_allclose(out["lower"], lo[acc].max(axis=0), rtol=1e-12)
    keep_all = estimators.create("bbrf", n=5, m=20, reject_maxcor=False)
    keep_all.update(x)
    assert keep_all.estimate()["windows"] == usable.sum() == 300
    assert keep_all.estimate()["windows_rejected"] == 0


def test_empty_intersection_is_reported_not_raised():
    """Real noise with m = 20: window boxes disagree and the strict box empties."""
    rng = np.random.default_rng(3)
    est = estimators.create("bbrf", n=3, m=20)
    est.update(bbrf_paper_rows(20 * 200, rng))
    out = est.estimate()
    lo, hi = np.array(out["lower"]), np.array(out["upper"])
    assert out["ready"] is True and out["empty"] is True
    assert out["empty_coords"] == np.flatnonzero(lo > hi).tolist() != []
    assert out["box_volume"] == 0.0 and "empty_box" in out["flags"]
    assert all(math.isfinite(v) for v in out["center"])


def test_not_ready_states(rng):
    est = estimators.create("bbrf", n=3, m=20)
    out = est.estimate()
    assert out["ready"] is False and "20 more rows" in out["reason"]
    est.update(bbrf_paper_rows(15, rng))
    out = est.estimate()
    assert out["ready"] is False and "5 more rows" in out["reason"]
    assert out["pending_rows"] == 15 and out["lower"] is None
    # all windows rejected: equicorrelated data fails Kalman's test
    chol = np.linalg.cholesky(np.full((3, 3), 0.6) + 0.4 * np.eye(3))
    bad = estimators.create("bbrf", n=3, m=200)
    bad.update(rng.standard_normal((1000, 3)) @ chol.T)
    out = bad.estimate()
    assert out["ready"] is False and out["windows_rejected"] == 5 and out["windows"] == 0
    assert "no_window_accepted" in out["flags"] and "maxcor_not_one" in out["flags"]
    assert out["vertices"] is not None and out["maxcor_one"] is False


def test_degenerate_windows_are_counted(rng):
    est = estimators.create("bbrf", n=3, m=20)
    x = bbrf_paper_rows(60, rng)
    x[20:40] = 1.0                                          # a constant window: rank 1
    est.update(x)
    out = est.estimate()
    assert out["windows_degenerate"] == 1 and out["windows"] + out["windows_rejected"] == 2


# ---------------------------------------------------- robust, real noise
def _real_noise_study(m: int, windows: int, coverage: float, runs: int, seed: int):
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(runs):
        x = bbrf_paper_rows(m * windows, rng)
        robust = estimators.create("bbrf", n=3, m=m, intersection="robust", coverage=coverage)
        robust.update(x)
        out = robust.estimate()
        strict = {"lower": out["strict_lower"], "upper": out["strict_upper"]}
        rows.append((
            (not out["empty"]) and _inside(out),
            out["box_volume"],
            out["total_simplex_volume"],
            out["strict_empty"],
            (not out["strict_empty"]) and _inside(strict),
        ))
    ok, vol, tot, s_empty, s_ok = (np.array(c, dtype=float) for c in zip(*rows, strict=True))
    return ok, vol, tot, s_empty, s_ok


@pytest.mark.parametrize("m,windows,coverage", [(100, 300, 0.95), (20, 400, 0.8)])
def test_robust_box_on_real_noise_contains_truth(m, windows, coverage):
    """Real Gaussian noise, delta = 0.3, n = 3, 50 runs.

    The robust box is non-empty and contains alpha in >= 95 % of the runs and
    is smaller than the total simplex of all data in every run, while the
    strict box is empty or misses alpha in most runs. At m = 20 about 12 % of
    the accepted window boxes exclude alpha_2 (small-sample violation of the
    Frisch assumptions), so no bound that more than 88 % of the windows agree
    on can contain it: the default coverage 0.95 misses there, 0.8 works.
    """
    ok, vol, tot, s_empty, s_ok = _real_noise_study(m, windows, coverage, 50, seed=m)
    assert ok.mean() >= 0.95, ok.mean()
    assert (vol < tot).all(), (vol.max(), tot.min())
    assert s_ok.mean() <= 0.5, s_ok.mean()
    if m == 20:
        assert s_empty.mean() >= 0.9


def test_default_coverage_misses_at_small_windows():
    """The limit documented above: m = 20 and coverage 0.95 exclude alpha_2."""
    ok, *_ = _real_noise_study(20, 300, 0.95, 10, seed=1)
    assert ok.mean() <= 0.2


def test_p2_sketch_tracks_exact_quantiles():
    rng = np.random.default_rng(9)
    x = bbrf_paper_rows(20 * 3000, rng)
    est = estimators.create("bbrf", n=3, m=20, intersection="robust", coverage=0.9)
    for chunk in np.array_split(x, 7):
        est.update(chunk)
    usable, maxcor, lo, hi = window_boxes(_block_covs(x, 20), 2)
    acc = usable & maxcor
    out = est.estimate()
    assert out["windows"] == acc.sum()
    for i in range(2):    # rank error of the P^2 estimate below 1.5 %
        assert abs((lo[acc, i] <= out["lower"][i]).mean() - 0.9) < 0.015
        assert abs((hi[acc, i] <= out["upper"][i]).mean() - 0.1) < 0.015
    exact = estimators.create("bbrf", n=3, m=20, intersection="robust", coverage=0.9,
                              expiry=10_000)
    exact.update(x)
    np.testing.assert_allclose(exact.estimate()["lower"], np.quantile(lo[acc], 0.9, axis=0),
                               rtol=1e-12)


def test_robust_with_coverage_one_is_strict(rng):
    x = bbrf_paper_rows(20 * 50, rng, noise=False)
    a = estimators.create("bbrf", **PAPER)
    b = estimators.create("bbrf", **PAPER, intersection="robust", coverage=1.0)
    a.update(x)
    b.update(x)
    assert a.estimate()["lower"] == b.estimate()["lower"]
    assert a.estimate()["upper"] == b.estimate()["upper"]


# ----------------------------------------------------------------- expiry
def test_expiry_follows_a_parameter_change():
    """alpha jumps from (1.5, 1.2) to (0.9, 0.6); windows keep the paper's analytic noise."""
    rng = np.random.default_rng(12)
    m = 20
    before = bbrf_paper_rows(m * 100, rng, noise=False)
    after = bbrf_paper_rows(m * 100, rng, noise=False)
    new_alpha = np.array([0.9, 0.6])
    after[:, 2] = -(after[:, :2] @ new_alpha)
    forever = estimators.create("bbrf", **PAPER)
    recent = estimators.create("bbrf", **PAPER, expiry=30)
    for est in (forever, recent):
        est.update(before)
        est.update(after)
    f, r = forever.estimate(), recent.estimate()
    assert not _inside(f, new_alpha)                # empty or still around the old alpha
    assert _inside(r, new_alpha) and not r["empty"]
    # expiry box = intersection of the last 30 accepted window boxes
    covs = _block_covs(np.vstack([before, after]), m, PAPER["noise_cov"])
    usable, maxcor, lo, hi = window_boxes(covs, 2)
    acc = np.flatnonzero(usable & maxcor)[-30:]
    np.testing.assert_allclose(r["lower"], lo[acc].max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(r["upper"], hi[acc].min(axis=0), rtol=1e-12)


# ----------------------------------------------- conformance of all modes
VARIANTS = [
    {"window": "sliding"},
    {"window": "sliding", "demean": True, "intersection": "robust", "coverage": 0.8},
    {"intersection": "robust"},
    {"intersection": "robust", "expiry": 7},
    {"expiry": 5, "reject_maxcor": False},
    {"demean": True, "normalize": 0},
    {"noise_cov": [[0.3, 0.01, 0.0], [0.01, 0.3, 0.0], [0.0, 0.0, 1.1]]},
    {"noise_cov": None, "window": "sliding", "intersection": "robust"},   # real noise
    {"noise_cov": None, "demean": True},                                  # empties
]


def _same_state(a, b):
    if isinstance(a, dict):
        assert set(a) == set(b)
        for k in a:
            _same_state(a[k], b[k])
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same_state(x, y)
    else:
        assert a == b


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: ",".join(f"{k}={v[k]}" for k in v))
def test_modes_round_trip_and_split_exactly(variant):
    """State round trip through the wire codec, split batches and single rows."""
    cfg = {**PAPER, **variant}
    rng = np.random.default_rng(21)
    x = estimators.get("bbrf").simulate(cfg, 20 * 260 + 7, rng)   # > 200 windows: P^2 engaged
    one = estimators.create("bbrf", **cfg)
    one.update(x)
    split = estimators.create("bbrf", **cfg)
    for chunk in np.array_split(x, [1, 19, 20, 21, 2000, 2013]):
        split.update(chunk)
    assert _close(split, one)
    rows = estimators.create("bbrf", **cfg)
    for r in x[:300]:
        rows.update(r[None])
    head = estimators.create("bbrf", **cfg)
    head.update(x[:300])
    assert _close(rows, head)
    restored = estimators.from_state(wire.decode(wire.encode(one.state())))
    _same_state(one.state(), restored.state())
    more = estimators.get("bbrf").simulate(cfg, 333, rng)
    one.update(more)
    restored.update(more)
    _same_state(one.state(), restored.state())
    assert restored.estimate() == one.estimate()
    one.reset()
    _same_state(one.state(), estimators.create("bbrf", **cfg).state())


def _close(a, b) -> bool:
    ea, eb = a.estimate(), b.estimate()
    assert set(ea) == set(eb)
    for key in ea:
        va, vb = ea[key], eb[key]
        if key != "flags" and isinstance(va, (list, float)):
            np.testing.assert_allclose(np.array(va, dtype=float), np.array(vb, dtype=float),
                                       rtol=1e-10, atol=1e-12, err_msg=key)
        else:
            assert va == vb, key
    return True


def test_config_checks():
    with pytest.raises(estimators.ConfigError) as info:
        estimators.create("bbrf", n=3, m=3, demean=True)
    assert info.value.param == "m"
    est = estimators.create("bbrf", n=3, m=2, noise_cov=[0.1, 0.1, 0.1])   # fine with noise
    assert est.config.noise_cov == (0.1, 0.1, 0.1)
    with pytest.raises(estimators.ConfigError) as info:
        estimators.create("bbrf", n=3, noise_cov=[[0.1, 0, 0], [0, 0.1, 0]])
    assert info.value.param == "noise_cov"
    assert estimators.create("bbrf", n=4).config.normalize == 3
    schema = estimators.kinds()["bbrf"]["config"]
    assert {"n", "m", "window", "noise_cov", "normalize", "demean", "intersection",
            "coverage", "expiry", "reject_maxcor"} == set(schema)
    assert schema["window"]["default"] == "block" and schema["coverage"]["default"] == 0.95


def test_box_volume_helper_matches_estimate(rng):
    est = estimators.create("bbrf", **PAPER)
    est.update(bbrf_paper_rows(400, rng, noise=False))
    out = est.estimate()
    assert out["box_volume"] == pytest.approx(
        float(box_volume(np.array(out["lower"]), np.array(out["upper"]))), rel=1e-15)


@pytest.mark.parametrize("window", ["block", "sliding"])
def test_long_batches_are_processed_in_bounded_chunks(window):
    """A batch is cut so that at most _STACK_FLOATS of window covariances are stacked."""
    rng = np.random.default_rng(30)
    cfg = {"n": 3, "m": 20, "window": window, "intersection": "robust"}
    x = bbrf_paper_rows(20 * 250 + 3, rng)
    whole = estimators.create("bbrf", **cfg)
    whole.update(x)
    small = estimators.create("bbrf", **cfg)
    small._STACK_FLOATS = 9 * 7                    # 7 windows per chunk
    small.update(x)
    assert _close(small, whole)
    assert small.estimate()["windows"] + small.estimate()["windows_rejected"] > 200
