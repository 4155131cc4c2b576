"""Issue 14, finding 3: one expensive session must not freeze the others."""

from __future__ import annotations

import time

import numpy as np
import pytest

from frisch import estimators
from frisch.service import session as session_mod
from frisch.service.session import Session


def _session(name: str, kind: str = "rls") -> Session:
    cls = estimators.get(kind)
    cfg = cls.example_config()
    sess = Session(name, estimators.create(kind, **cfg))
    sess.ingest(cls.simulate(cfg, 50, np.random.default_rng(1)), None, None)
    return sess


def _slow(monkeypatch, seconds: float) -> Session:
    """A ``frisch`` session whose every solve (also on the session's copies) is slow."""
    cls = estimators.get("frisch")
    real = cls.estimate

    def slow_estimate(self):
        t0 = time.thread_time()
        while time.thread_time() - t0 < seconds:      # CPU seconds (a solve's cost), held GIL
            pass
        return real(self)

    monkeypatch.setattr(cls, "estimate", slow_estimate)
    return _session("slow", "frisch")


def test_over_budget_session_serves_its_last_estimate_flagged(monkeypatch):
    monkeypatch.setattr(session_mod, "SOLVE_BUDGET", 0.05)
    slow, fast = _slow(monkeypatch, 0.2), _session("fast")
    first = slow.current_estimate()                  # measured: 0.2 s > budget
    assert "solve_budget" in first["flags"] and first["solve_seconds"] >= 0.2
    more = np.random.default_rng(2).standard_normal((5, slow.estimator.width))
    slow.ingest(more, None, None)
    fast.ingest(more[:, :fast.estimator.width], None, None)
    # a wildcard query / publisher pass visits both: bounded by the fast one's cost
    t0 = time.perf_counter()
    for _ in range(20):
        a = slow.current_estimate()
        b = fast.current_estimate()
    elapsed = time.perf_counter() - t0
    assert elapsed < 0.1, f"20 passes over both sessions took {elapsed:.3f} s"
    assert "solve_budget" in a["flags"] and a["samples"] == first["samples"]
    assert a["stream"]["samples"] == first["samples"] + 5      # the counters are current
    assert "solve_budget" not in b.get("flags", []) and b["samples"] == 55


def test_over_budget_session_is_solved_again_after_its_spacing(monkeypatch):
    monkeypatch.setattr(session_mod, "SOLVE_BUDGET", 0.01)
    monkeypatch.setattr(session_mod, "BUDGET_SPACING", 2.0)
    slow = _slow(monkeypatch, 0.03)
    slow.current_estimate()
    slow.ingest(np.zeros((3, slow.estimator.width)) + 0.5, None, None)
    assert slow.current_estimate()["samples"] == 50           # within the spacing: last one
    time.sleep(0.1)
    assert slow.current_estimate()["samples"] == 53           # spacing passed: solved again


def test_good_sessions_carry_no_budget_flag():
    out = _session("ok").current_estimate()
    assert "solve_budget" not in out.get("flags", []) and "solve_seconds" not in out


@pytest.mark.parametrize("n", [13, 32])
def test_frisch_pair_beyond_its_cost_cap_is_refused_at_create(n):
    with pytest.raises(estimators.CostError) as info:
        estimators.create("frisch-pair", n=n)
    assert info.value.code == "limit_exceeded" and info.value.param == "n"


def test_daemon_refuses_the_expensive_config_with_limit_exceeded():
    from frisch.service.config import Limits
    from frisch.service.errors import DaemonError
    from frisch.service.registry import Registry

    reg = Registry("frisch", ["**"], Limits())
    with pytest.raises(DaemonError) as info:
        reg.add("p", "frisch-pair", {"n": 32})
    assert info.value.code == "limit_exceeded" and "n=32" in info.value.message
    reg.add("q", "frisch-pair", {"n": 12})


def test_cost_is_the_solve_cpu_time_not_time_spent_waiting(monkeypatch):
    """A solve's cost (which throttles publications: at most every 10 x cost) is its
    thread's CPU time: a solve that waited 50 ms (for the GIL or a lock under load,
    here a sleep) is still a cheap one. Measured as wall time it made every busy
    session of a loaded daemon look expensive and cut its publications."""
    cls = estimators.get("rls")
    real = cls.estimate

    def waiting_estimate(self):
        time.sleep(0.05)                    # gives the CPU away, as a GIL wait does
        return real(self)

    monkeypatch.setattr(cls, "estimate", waiting_estimate)
    sess = _session("waits")
    sess.current_estimate()
    assert 0.0 < sess.estimate_cost < 0.01
    assert "solve_budget" not in sess.current_estimate().get("flags", [])
