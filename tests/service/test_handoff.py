"""When the daemon's loops yield the GIL (service/handoff.py): often while a query runs."""

from __future__ import annotations

import threading
import time

import pytest

from frisch.service import Daemon, DaemonConfig
from frisch.service import handoff as handoff_module
from frisch.service.handoff import IDLE_EVERY, Handoff


class Clock:
    """A fake perf_counter and sleep: every yield is recorded with the time it happened."""

    def __init__(self) -> None:
        self.now = 0.0
        self.sleeps: list[float] = []

    def perf_counter(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds == 0
        self.sleeps.append(self.now)


@pytest.fixture()
def clock(monkeypatch: pytest.MonkeyPatch) -> Clock:
    c = Clock()
    monkeypatch.setattr(handoff_module.time, "perf_counter", c.perf_counter)
    monkeypatch.setattr(handoff_module.time, "sleep", c.sleep)
    return c


def _loop(h: Handoff, clock: Clock, seconds: float, step: float = 1e-5,
          every: float = 1e-4) -> int:
    """A loop of ``seconds`` of work in ``step``s, pausing at each step; returns its yields."""
    before = len(clock.sleeps)
    last = clock.now
    end = clock.now + seconds
    while clock.now < end:
        clock.now += step
        last = h.pause(last, every)
    return len(clock.sleeps) - before


def test_without_a_handler_in_flight_a_loop_yields_once_per_idle_period(clock: Clock) -> None:
    h = Handoff()
    assert not h.waiting()
    n = _loop(h, clock, 0.1)
    assert n == pytest.approx(0.1 / IDLE_EVERY, abs=1)           # ~100, not ~1000
    gaps = [b - a for a, b in zip(clock.sleeps[:-1], clock.sleeps[1:], strict=True)]
    assert min(gaps) > IDLE_EVERY


def test_while_a_handler_runs_the_loop_yields_at_its_own_period(clock: Clock) -> None:
    h = Handoff()
    with h.handler():
        assert h.waiting()
        n = _loop(h, clock, 0.1, every=1e-4)
    assert n == pytest.approx(0.1 / 1.1e-4, rel=0.1)             # every 100 µs (+ one step)
    assert not h.waiting()
    assert _loop(h, clock, 0.01) <= 0.01 / IDLE_EVERY + 1        # back to the idle period


def test_a_handler_that_raises_is_no_longer_in_flight() -> None:
    h = Handoff()
    with pytest.raises(RuntimeError), h.handler():
        raise RuntimeError("bad query")
    assert not h.waiting()


def test_handlers_on_two_threads_are_in_flight_until_both_return() -> None:
    h = Handoff()
    inside, release = threading.Event(), threading.Event()

    def other() -> None:
        with h.handler():
            inside.set()
            release.wait(10)

    t = threading.Thread(target=other)
    t.start()
    assert inside.wait(10)
    with h.handler():
        pass                      # this thread's handler returns; the other one still runs
    assert h.waiting()
    release.set()
    t.join(10)
    assert not h.waiting()


def test_the_daemons_query_handlers_are_what_the_loops_see() -> None:
    d = Daemon(DaemonConfig(listen=[], id="handoff-test"))
    assert d.ingest.handoff is d.publisher.handoff is d.queries.handoff
    seen: list[bool] = []

    def handler(query: object) -> None:
        seen.append(d.ingest.handoff.waiting())
        raise ValueError("the handler's own error")

    wrapped = d.queries._timed("estimate", handler)
    with pytest.raises(ValueError):
        wrapped(object())
    assert seen == [True] and not d.publisher.handoff.waiting()


class RecordingCalm:
    """Stands in for the handoff's event: records each wait, returns at once."""

    def __init__(self, clock: Clock, seconds: float) -> None:
        self.clock, self.seconds, self.waits = clock, seconds, 0

    def wait(self, timeout: float) -> bool:
        self.waits += 1
        self.clock.now += self.seconds          # the loop waited this long
        return True

    def set(self) -> None:
        pass

    def clear(self) -> None:
        pass


def test_an_urgent_handler_makes_the_loops_wait_at_most_half_their_time(clock: Clock) -> None:
    h = Handoff()
    calm = h._calm = RecordingCalm(clock, 0.005)      # each wait lasts 5 ms
    with h.handler(), h.urgent():
        _loop(h, clock, 0.1)                          # 100 ms of work in 10 µs steps
    # after each 5 ms wait the loop works 5 ms before it may wait again: of the 100 ms,
    # half waiting, half working
    assert calm.waits == pytest.approx(0.1 / (2 * 0.005), abs=1)
    before = calm.waits
    with h.handler():
        _loop(h, clock, 0.05)                         # in flight, not urgent: no waits
    assert calm.waits == before


def test_a_loop_at_its_pause_waits_until_the_urgent_handler_is_done(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(handoff_module, "URGENT_WAIT", 10.0)
    h = Handoff()
    entered, leave = threading.Event(), threading.Event()
    order: list[str] = []

    def wildcard() -> None:
        with h.handler(), h.urgent():
            entered.set()
            leave.wait(10)
            order.append("handler done")

    t = threading.Thread(target=wildcard)
    t.start()
    assert entered.wait(10)
    releaser = threading.Timer(0.2, leave.set)
    releaser.start()
    h.pause(0.0, 1e-4)                                # blocks: the handler is urgent
    order.append("loop resumed")
    t.join(10)
    releaser.join(10)
    assert order == ["handler done", "loop resumed"]
    assert not h.waiting()


def test_a_stuck_urgent_handler_holds_a_loop_for_urgent_wait_only(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(handoff_module, "URGENT_WAIT", 0.05)
    h = Handoff()
    stuck = threading.Event()

    def wildcard() -> None:
        with h.handler(), h.urgent():
            stuck.wait(10)

    t = threading.Thread(target=wildcard)
    t.start()
    try:
        while not h.waiting():
            pass
        t0 = time.perf_counter()
        h.pause(0.0, 1e-4)
        assert 0.04 < time.perf_counter() - t0 < 5.0   # it gave up after URGENT_WAIT
    finally:
        stuck.set()
        t.join(10)
