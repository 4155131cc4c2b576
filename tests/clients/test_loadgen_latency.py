"""The load generator's query measurement: no coordinated omission, no dropped samples.

Everything here runs in virtual time (a fake clock that only the fake sleep
and the fake service advance): no sleeping, no zenoh, no timing assertions
on the real machine.
"""

from __future__ import annotations

import math

import pytest

from frisch.clients.loadgen import Decimator, LatencyHistogram, latency_summary, run_schedule

RATE = 200.0            # queries/s: one due every 5 ms
SERVICE = 0.001         # 1 ms per query
STALL = 0.200           # ... except every 1000th, which takes 200 ms
EVERY = 1000
QUERIES = 10 * EVERY

# The truth, derived from the intended send times. Query n is due at n * 5 ms.
# Take a stalled query at due time 0: it ends at 200 ms (latency 200 ms). The
# j-th query after it (due at 5j ms) cannot start before the one before it
# ends: it starts at 200 + (j - 1) ms while that is later than 5j, i.e. for
# j <= 49, and ends at 200 + j ms: latency 200 - 4j ms (196, 192, ..., 4 ms).
# Query j = 50 starts on time at 250 ms: from there on 1 ms each until the
# next stall. Per 1000 queries: 950 at 1 ms, 49 at 4..196 ms, one at 200 ms.
# p99 is the smallest value with >= 99 % of the samples at or below it, the
# 990th of 1000 in ascending order: after the 950 at 1 ms, the 40th of
# 4, 8, ..., 196, i.e. 4 * 40 = 160 ms. Max = 200 ms.
TRUE_P99_MS = 160.0
TRUE_MAX_MS = 200.0
# The old loop timed each query from its actual `get` call: 9 990 queries of
# 1 ms and 10 of 200 ms, so p99 = 1 ms: the stall is invisible.
OLD_P99_MS = 1.0
TOLERANCE = 0.02        # HDR buckets are 0.1 % wide at 3 significant digits


class VirtualTime:
    """A clock that moves only when the loop sleeps or a query is served."""

    def __init__(self) -> None:
        self.now = 0.0
        self.calls = 0

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0
        self.now += seconds

    def serve(self) -> tuple[int, int]:
        stalled = self.calls % EVERY == 0
        self.calls += 1
        self.now += STALL if stalled else SERVICE
        return 1, 0


def old_query_loop(vt: VirtualTime, *, rate: float, t0: float, deadline: float,
                   max_queries: int) -> list[float]:
    """The query loop as it was (reference): each query timed from its own `get` call."""
    lat = Decimator(200_000)
    n = 0
    while n < max_queries:
        now = vt.clock()
        if now >= deadline:
            break
        due = t0 + n / rate
        if now < due:
            vt.sleep(min(due - now, 0.05))
            continue
        a = vt.clock()
        vt.serve()
        dt = vt.clock() - a
        n += 1
        if lat.offer():
            lat.add(dt)
    return lat.items


def _new(vt: VirtualTime) -> tuple[int, LatencyHistogram, LatencyHistogram]:
    lat, svc = LatencyHistogram(), LatencyHistogram()
    n = run_schedule(vt.serve, rate=RATE, t0=0.0, deadline=1e9, max_queries=QUERIES,
                     clock=vt.clock, sleep=vt.sleep, latency=lat, service=svc)
    return n, lat, svc


def _truthful(summary: dict) -> bool:
    return (math.isclose(summary["p99"], TRUE_P99_MS, rel_tol=TOLERANCE)
            and math.isclose(summary["max"], TRUE_MAX_MS, rel_tol=1e-9))


def test_stall_replay_new_loop_reports_latency_from_intended_send_time() -> None:
    n, lat, svc = _new(VirtualTime())
    s = lat.summary()
    assert n == QUERIES and s["count"] == QUERIES
    assert s["p99"] == pytest.approx(TRUE_P99_MS, rel=TOLERANCE)
    assert s["max"] == pytest.approx(TRUE_MAX_MS, rel=1e-9)
    assert s["p50"] == pytest.approx(1.0, rel=TOLERANCE)
    assert _truthful(s)
    # the service time (from the actual call) is the old, kinder figure
    assert svc.summary()["p99"] == pytest.approx(OLD_P99_MS, rel=TOLERANCE)


def test_stall_replay_old_loop_fails_the_same_assertion() -> None:
    old = latency_summary(old_query_loop(VirtualTime(), rate=RATE, t0=0.0, deadline=1e9,
                                         max_queries=QUERIES))
    assert old["p99"] == pytest.approx(OLD_P99_MS, rel=TOLERANCE)
    assert not _truthful(old)


def test_schedule_without_stalls_measures_the_service_time() -> None:
    class Steady(VirtualTime):
        def serve(self) -> tuple[int, int]:
            self.now += SERVICE
            return 1, 0

    n, lat, _svc = _new(Steady())
    assert n == QUERIES
    assert lat.summary()["p99"] == pytest.approx(1.0, rel=TOLERANCE)


def test_histogram_keeps_every_sample_and_the_exact_max() -> None:
    # the old store (Decimator, 200 000 items) halved itself when full and
    # could lose the largest sample; the histogram keeps all of them
    n = 450_000
    worst = 1.234567891          # seconds: not a bucket edge
    h = LatencyHistogram()
    d = Decimator(200_000)
    for i in range(n):
        x = worst if i == 1 else 0.001 + (i % 1000) * 1e-6
        h.record(x)
        if d.offer():
            d.add(x)
    s = h.summary()
    assert s["count"] == n
    assert s["max"] == worst * 1e3                         # exact, not the bucket's edge
    assert latency_summary(d.items)["max"] < worst * 1e3   # the old store dropped it
    assert latency_summary(d.items)["count"] < n
    back = LatencyHistogram.decode(h.encode())             # as sent over the pipe
    assert back.summary() == s


def test_histogram_empty_and_merge() -> None:
    empty = LatencyHistogram().summary()
    assert empty["count"] == 0 and empty["p99"] is None and empty["max"] is None
    a, b = LatencyHistogram().extend([0.001, 0.002]), LatencyHistogram().extend([0.5])
    a.merge(b)
    assert a.summary()["count"] == 3 and a.summary()["max"] == 500.0
