"""``BBRF.update_many``: block windows of many estimators in stacked numpy calls.

Every state must be bit for bit what one ``update`` per estimator leaves, for
every mode (``demean``, known noise, robust intersection, expiry, Maxcor kept
or rejected, several widths), with estimators of different configs mixed in
one call, and with refused batches among them.
"""

from __future__ import annotations

import numpy as np
import pytest

from frisch import estimators
from frisch.estimators.checks import assert_same_state
from frisch.estimators.static import bbrf_paper_rows

BBRF = estimators.get("bbrf")

CONFIGS = [
    {"n": 3, "m": 20},
    {"n": 3, "m": 20, "demean": True},
    {"n": 3, "m": 5, "noise_cov": [0.1, 0.2, 0.05]},
    {"n": 3, "m": 8, "intersection": "robust", "coverage": 0.8},
    {"n": 3, "m": 8, "expiry": 3},
    {"n": 3, "m": 8, "reject_maxcor": False},
    {"n": 4, "m": 6, "normalize": 1},
    {"n": 3, "m": 10, "window": "sliding"},
]


def _stream(n: int, rows: int, seed: int) -> np.ndarray:
    if n == 3:
        return bbrf_paper_rows(rows, np.random.default_rng(seed), delta=0.3, noise=True, n=3)
    rng = np.random.default_rng(seed)
    return rng.normal(size=(rows, n)) @ rng.normal(size=(n, n))


def _refusals() -> tuple[dict[int, str], object]:
    codes: dict[int, str] = {}

    def refused(i: int, exc: Exception) -> None:
        assert isinstance(exc, estimators.RowsError), repr(exc)
        codes[i] = exc.code
    return codes, refused


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mixed_configs_equal_one_update_each(seed):
    rng = np.random.default_rng(seed)
    cfgs = [CONFIGS[i % len(CONFIGS)] for i in range(3 * len(CONFIGS))]
    many = [BBRF(**c) for c in cfgs]
    single = [BBRF(**c) for c in cfgs]
    streams = [_stream(c["n"], 4000, 100 * seed + i) for i, c in enumerate(cfgs)]
    at = [0] * len(cfgs)
    for rnd in range(12):
        batches = []
        for i in range(len(cfgs)):
            k = int(rng.choice([1, 2, 5, 19, 20, 21, 64]))
            batches.append(streams[i][at[i]: at[i] + k])
            at[i] += k
        if rnd == 5:
            batches[4] = np.vstack([batches[4], np.full((1, cfgs[4]["n"]), np.inf)])
            batches[9] = np.zeros((2, cfgs[9]["n"] + 1))
        codes, refused = _refusals()
        taken = BBRF.update_many(many, batches, refused)
        for i, (est, rows) in enumerate(zip(single, batches, strict=True)):
            try:
                est.update(rows)
            except estimators.RowsError as exc:
                assert not taken[i] and codes[i] == exc.code
            else:
                assert taken[i] and i not in codes
            assert_same_state(many[i].state(), est.state(), f"round {rnd} [{i}] {cfgs[i]}")
    # the estimates too (caches built from the stacked windows)
    for a, b in zip(many, single, strict=True):
        assert a.estimate() == b.estimate()


def test_block_windows_take_the_stacked_path(monkeypatch):
    """Block-window estimators are never updated one by one (``_update`` is not called)."""
    calls = []
    original = BBRF._update

    def counted(self, x):
        calls.append(self.config.window)
        return original(self, x)

    monkeypatch.setattr(BBRF, "_update", counted)
    ests = [BBRF(n=3, m=20) for _ in range(5)] + [BBRF(n=3, m=20, window="sliding")]
    batches = [_stream(3, 45, i) for i in range(6)]
    codes, refused = _refusals()
    assert BBRF.update_many(ests, batches, refused) == [True] * 6
    assert calls == ["sliding"]
    assert [e.samples for e in ests] == [45] * 6
    assert all(e.estimate()["windows"] + e.estimate()["windows_rejected"]
               + e.estimate()["windows_degenerate"] == 2 for e in ests[:5])


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_overflowing_moments_are_refused_alone():
    """A batch whose total scatter overflows: that estimator refuses (state unchanged),
    the others in the same call go on."""
    near = BBRF(n=3, m=4).state()
    # the largest double: adding any square above half its ulp (~1e292) overflows
    near["data"]["tot_scatter"] = np.full((3, 3), np.finfo(np.float64).max)
    ests = [BBRF(n=3, m=4), BBRF.from_state(near), BBRF(n=3, m=4)]
    before = [e.state() for e in ests]
    rows = _stream(3, 6, 7) / np.abs(_stream(3, 6, 7)).max() * 1e149
    codes, refused = _refusals()
    taken = BBRF.update_many(ests, [rows, rows, rows], refused)
    assert taken == [True, False, True]
    assert codes == {1: "degenerate"}
    assert_same_state(ests[1].state(), before[1])
    with pytest.raises(estimators.RowsError) as err:
        BBRF.from_state(near).update(rows)
    assert err.value.code == "degenerate"


def test_stacks_are_bounded(monkeypatch):
    """More windows than one stack holds are solved in several stacks, the same states."""
    from frisch.estimators.static import _stacked

    monkeypatch.setattr(_stacked, "STACK_FLOATS", 9 * 7)        # 7 windows per stack
    many = [BBRF(n=3, m=4) for _ in range(6)]
    single = [BBRF(n=3, m=4) for _ in range(6)]
    batches = [_stream(3, 4 * (i + 1) + 1, i) for i in range(6)]  # 1..6 windows each
    codes, refused = _refusals()
    assert BBRF.update_many(many, batches, refused) == [True] * 6
    for a, b, rows in zip(many, single, batches, strict=True):
        b.update(rows)
        assert_same_state(a.state(), b.state())
