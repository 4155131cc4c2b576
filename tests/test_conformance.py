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

from frisch import estimators, wire
from tests.compare import assert_close as _assert_close
from tests.compare import same_state as _same_state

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
