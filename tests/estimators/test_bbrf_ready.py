"""``BBRF.ready_estimate``: the common state's estimate on Python floats.

It must be ``general_estimate``'s dict, key for key (in order: the encoded
bytes of a publication follow it) and bit for bit, on every state it accepts,
and it must decline every state it does not cover. The batched form
(``batch_inputs`` / ``solve_batch`` / ``estimate_solved``) must give what
``estimate()`` gives, also when a sample arrives between its steps.
"""

from __future__ import annotations

import numpy as np
import pytest

from frisch import estimators, wire
from frisch.estimators.static import bbrf_paper_rows, frisch_set
from frisch.estimators.static._report import general_estimate

BBRF = estimators.get("bbrf")

CONFIGS = [
    {"n": 3, "m": 20},
    {"n": 3, "m": 20, "demean": True},
    {"n": 3, "m": 5, "noise_cov": [0.1, 0.2, 0.05]},
    {"n": 3, "m": 8, "reject_maxcor": False},
    {"n": 4, "m": 6, "normalize": 1},
    {"n": 3, "m": 10, "window": "sliding"},
    {"n": 2, "m": 4},
]
DECLINED = [
    {"n": 3, "m": 8, "intersection": "robust", "coverage": 0.8},
    {"n": 3, "m": 8, "expiry": 3},
]


def _stream(n: int, rows: int, seed: int) -> np.ndarray:
    if n == 3:
        return bbrf_paper_rows(rows, np.random.default_rng(seed), delta=0.3, noise=True, n=3)
    rng = np.random.default_rng(seed)
    return rng.normal(size=(rows, n)) @ rng.normal(size=(n, n))


@pytest.mark.parametrize("config", CONFIGS)
def test_ready_estimate_is_the_general_estimate_bit_for_bit(config):
    est = BBRF(**config)
    x = _stream(config["n"], 400, seed=7)
    covered = 0
    for start in range(0, 400, 13):
        est.update(x[start:start + 13])
        ready = est.ready_estimate()
        general = general_estimate(est)
        if ready is None:
            continue
        covered += 1
        out, finite = ready
        assert finite
        assert list(out) == list(general)
        assert wire.encode(out) == wire.encode(general)      # every bit, in key order
    assert covered >= 20


def test_ready_estimate_covers_empty_boxes_and_maxcor_flags():
    # windows of pure noise: the strict intersection empties, Maxcor fails
    est = BBRF(n=3, m=5, reject_maxcor=False)
    est.update(np.random.default_rng(3).normal(size=(200, 3)))
    out, finite = est.ready_estimate()
    assert finite and out["empty"] and "empty_box" in out["flags"]
    assert wire.encode(out) == wire.encode(general_estimate(est))


@pytest.mark.parametrize("config", DECLINED)
def test_other_states_are_declined(config):
    est = BBRF(**config)
    assert est.ready_estimate() is None                 # no window yet
    est.update(_stream(3, 200, seed=2))
    assert est.ready_estimate() is None
    assert est.estimate() == est._finish(lambda: general_estimate(est))


def test_a_non_finite_number_sends_the_estimate_to_the_exact_check():
    est = BBRF(n=3, m=20)
    est.update(_stream(3, 100, seed=5))
    est._gamma = est._gamma.copy()
    est._gamma[0] = np.inf                 # as an overflowing state would hold
    out, finite = est.ready_estimate()
    assert not finite
    solved = BBRF.estimate_many([est])[0]
    assert solved["lower"][0] is None and "non_finite:lower[0]" in solved["flags"]
    assert solved == est.estimate()


def test_batched_steps_equal_estimate_and_keep_the_window_cache():
    ests = [BBRF(n=3, m=20) for _ in range(5)]
    for i, e in enumerate(ests):
        e.update(_stream(3, 30 * (i + 1), seed=i))
    inputs = [e.batch_inputs() for e in ests]
    solved = BBRF.solve_batch(inputs)
    got = [e.estimate_solved(i, s) for e, i, s in zip(ests, inputs, solved, strict=True)]
    assert got == [BBRF.from_state(e.state()).estimate() for e in ests]
    # the latest windows' sets are cached now: the next inputs leave them out
    assert all(e.batch_inputs()[1] is None for e in ests)
    # a sample between the steps changes the window: the old window's set is not
    # cached as the new one's
    ests[0].update(_stream(3, 20, seed=8))
    inputs = [e.batch_inputs() for e in ests]
    assert inputs[0][1] is not None
    ests[0].update(_stream(3, 20, seed=9))
    solved = BBRF.solve_batch(inputs)
    ests[0].estimate_solved(inputs[0], solved[0])
    cached_cov, cached_set = ests[0]._last_set
    assert cached_cov is ests[0]._last_cov and cached_cov is not inputs[0][1]
    assert cached_set.lower.tolist() == frisch_set(cached_cov, 2).lower.tolist()
