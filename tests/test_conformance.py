"""One conformance suite over every registered estimator kind.

A kind passes by being registered: invalid configs are rejected naming the
parameter, bad rows leave the state unchanged, the state round-trips exactly
(through the wire codec, as snapshots do), the estimate is msgpack-able and
finite, and k single-row updates equal one k-row update where the method is
row-recursive.
"""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

import estimators
import wire

KINDS = sorted(estimators.kinds())
RECURSIVE = [k for k, v in estimators.kinds().items() if v["row_recursive"]]
N_ROWS = 240


def _walk_numbers(obj, path=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _walk_numbers(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _walk_numbers(v, f"{path}[{i}]")
    elif isinstance(obj, float):
        yield path, obj


def _assert_close(a, b, path="", rtol=1e-10, atol=1e-12):
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys differ"
        for k in a:
            _assert_close(a[k], b[k], f"{path}.{k}", rtol, atol)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{path}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_close(x, y, f"{path}[{i}]", rtol, atol)
    elif isinstance(a, float) or isinstance(b, float):
        assert b is not None and a is not None, f"{path}: {a!r} vs {b!r}"
        assert math.isclose(a, b, rel_tol=rtol, abs_tol=atol), f"{path}: {a!r} != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def _same_state(a, b):
    """Exact equality of two state() trees (arrays compared bit for bit)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b)
        for k in a:
            _same_state(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same_state(x, y)
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes()
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b)
    else:
        assert a == b, f"{a!r} != {b!r}"


def _fed(kind, n_rows=N_ROWS, seed=1):
    cls = estimators.get(kind)
    cfg = cls.example_config()
    est = estimators.create(kind, **cfg)
    rows = cls.simulate(cfg, n_rows, np.random.default_rng(seed))
    assert rows.shape == (n_rows, est.width)
    est.update(rows)
    return est, cfg, rows


def test_registry_lists_schemas():
    info = estimators.kinds()
    assert "frisch" in info and "bbrf" in info
    for kind, entry in info.items():
        assert entry["columns"], kind
        assert isinstance(entry["config"], dict) and entry["config"], kind


def test_unknown_kind():
    with pytest.raises(estimators.UnknownKindError):
        estimators.create("no-such-kind")


@pytest.mark.parametrize("kind", KINDS)
def test_invalid_configs_name_the_parameter(kind):
    cls = estimators.get(kind)
    assert cls.invalid_configs, f"{kind} lists no invalid configs to check"
    base = cls.example_config()
    for overrides, param in cls.invalid_configs:
        cfg = {**base, **overrides}
        with pytest.raises(estimators.ConfigError) as info:
            estimators.create(kind, **cfg)
        assert info.value.param == param, (overrides, str(info.value))
    with pytest.raises(estimators.ConfigError) as info:
        estimators.create(kind, **{**base, "no_such_parameter": 1})
    assert info.value.param == "no_such_parameter"


@pytest.mark.parametrize("kind", KINDS)
def test_bad_rows_leave_state_unchanged(kind):
    est, _, rows = _fed(kind)
    before = est.state()
    est_before = est.estimate()
    w = est.width
    bad_batches = [
        np.zeros((0, w)),                      # empty
        np.zeros((3, w + 1)),                  # wrong width
        np.zeros(w),                           # 1-D
        np.zeros((2, w, 1)),                   # 3-D
        np.vstack([rows[:3], np.full((1, w), np.nan)]),
        np.vstack([rows[:3], np.full((1, w), np.inf)]),
        [["a"] * w],                           # not numbers
    ]
    for bad in bad_batches:
        with pytest.raises(estimators.RowsError):
            est.update(bad)
        _same_state(before, est.state())
    assert est.estimate() == est_before


@pytest.mark.parametrize("kind", KINDS)
def test_estimate_is_plain_and_finite(kind):
    est, _, _ = _fed(kind)
    out = est.estimate()
    assert out["kind"] == kind
    assert out["samples"] == N_ROWS
    assert isinstance(out["ready"], bool)
    packed = msgpack.packb(out)             # plain types only: no default hook
    assert msgpack.unpackb(packed) == out
    for path, value in _walk_numbers(out):
        assert math.isfinite(value), f"{kind}{path} = {value}"
    assert not [f for f in out.get("flags", []) if f.startswith("non_finite")]


@pytest.mark.parametrize("kind", KINDS)
def test_fresh_estimate_is_not_ready_and_finite(kind):
    cls = estimators.get(kind)
    est = estimators.create(kind, **cls.example_config())
    out = est.estimate()
    assert out["samples"] == 0
    assert out["ready"] is False and out.get("reason"), out
    msgpack.packb(out)
    for path, value in _walk_numbers(out):
        assert math.isfinite(value), f"{kind}{path} = {value}"


@pytest.mark.parametrize("kind", KINDS)
def test_state_round_trip_is_exact(kind):
    est, cfg, _ = _fed(kind)
    st = est.state()
    restored = estimators.from_state(wire.decode(wire.encode(st)))
    _same_state(st, restored.state())
    assert restored.estimate() == est.estimate()
    # and both continue identically
    more = estimators.get(kind).simulate(cfg, 37, np.random.default_rng(7))
    est.update(more)
    restored.update(more)
    _same_state(est.state(), restored.state())
    assert restored.estimate() == est.estimate()


@pytest.mark.parametrize("kind", KINDS)
def test_reset_forgets_samples(kind):
    est, cfg, _ = _fed(kind)
    est.reset()
    fresh = estimators.create(kind, **cfg)
    _same_state(fresh.state(), est.state())


@pytest.mark.parametrize("kind", RECURSIVE)
def test_single_rows_equal_one_batch(kind):
    cls = estimators.get(kind)
    cfg = cls.example_config()
    rows = cls.simulate(cfg, 120, np.random.default_rng(3))
    one = estimators.create(kind, **cfg)
    one.update(rows)
    many = estimators.create(kind, **cfg)
    for r in rows:
        many.update(r[None, :])
    _assert_close(one.estimate(), many.estimate())


@pytest.mark.parametrize("kind", KINDS)
def test_split_batches_equal_one_batch(kind):
    """Any split of a stream gives the same estimate (all kinds, recursive or not)."""
    cls = estimators.get(kind)
    cfg = cls.example_config()
    rows = cls.simulate(cfg, 200, np.random.default_rng(4))
    one = estimators.create(kind, **cfg)
    one.update(rows)
    split = estimators.create(kind, **cfg)
    for chunk in np.array_split(rows, [13, 50, 51, 140]):
        split.update(chunk)
    _assert_close(one.estimate(), split.estimate())
