"""``@estimate`` queries answered by the loops at their pauses (service/inbox.py).

Real zenoh sessions on 127.0.0.1: one holds the inbox's queryable, another
sends the queries.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import zenoh

from frisch import estimators, wire
from frisch.service import Daemon, DaemonConfig
from frisch.service import inbox as inbox_module
from frisch.service.inbox import IDLE_AFTER, QueryInbox
from tests.e2e_support import endpoint, free_port

KEY = "inbox-test/**"


def _conf(port: int, listen: bool) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([endpoint(port)]))
    else:
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint(port)]))
    return conf


@pytest.fixture()
def sessions() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    port = free_port()
    server = zenoh.open(_conf(port, True))
    try:
        client = zenoh.open(_conf(port, False))
        try:
            yield server, client
        finally:
            client.close()
    finally:
        server.close()


@pytest.fixture()
def loops_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """The inbox's thread neither blocks in recv() nor answers on its own: only a loop
    (or a hand-over) answers, whatever the machine's load does to the loop's timing."""
    monkeypatch.setattr(inbox_module, "IDLE_AFTER", 600.0)
    monkeypatch.setattr(inbox_module, "SERVE_AFTER", 600.0)


class Recorder:
    """A handler that replies with the name of the thread that answered."""

    def __init__(self) -> None:
        self.threads: list[str] = []

    def __call__(self, query: zenoh.Query) -> None:
        with query:
            name = threading.current_thread().name
            self.threads.append(name)
            query.reply(query.key_expr, name.encode())


def _get(client: zenoh.Session, key: str = "inbox-test/a") -> list[str]:
    return [r.ok.payload.to_bytes().decode() for r in client.get(key, timeout=10.0)
            if r.ok is not None]


@contextlib.contextmanager
def declared(server: zenoh.Session, handle: Callable[[zenoh.Query], None] | None = None,
             cheap: Callable[[zenoh.Query], bool] = lambda q: True,
             settle: float = 0.3) -> Iterator[QueryInbox]:
    """An inbox on ``server``, given ``settle`` seconds for its queryable to be known."""
    inbox = QueryInbox(handle or Recorder(), cheap)
    inbox.declare(server, KEY)
    try:
        time.sleep(settle)
        yield inbox
    finally:
        inbox.stop()


class Loop:
    """A loop thread that pauses every 100 µs, as the ingest worker does."""

    def __init__(self, inbox: QueryInbox) -> None:
        self.inbox = inbox
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="test-loop")

    def _run(self) -> None:
        while not self.stop.is_set():
            self.inbox.poll()
            time.sleep(0.0001)

    def __enter__(self) -> Loop:
        self.thread.start()
        return self


    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(10)


def test_a_running_loop_answers_the_query_at_its_pause(sessions, loops_only) -> None:
    server, client = sessions
    with declared(server) as inbox:
        with Loop(inbox):
            for _ in range(5):
                assert _get(client) == ["test-loop"]
        assert inbox.status() == {"inline": 5, "threaded": 0, "handed_over": 0}


def test_with_no_loop_running_the_inbox_thread_answers(sessions) -> None:
    server, client = sessions
    # nobody paused: the thread waits in recv()
    with declared(server, settle=IDLE_AFTER + 0.3) as inbox:
        assert _get(client) == ["frischd-queries"]
        assert _get(client, "inbox-test/b/c") == ["frischd-queries"]
        assert inbox.status() == {"inline": 0, "threaded": 2, "handed_over": 0}


def test_a_slow_query_is_handed_to_the_inbox_thread_not_answered_by_the_loop(
        sessions, loops_only) -> None:
    server, client = sessions
    with declared(server, cheap=lambda q: not str(q.key_expr).endswith("/slow")) as inbox:
        with Loop(inbox):
            assert _get(client, "inbox-test/slow") == ["frischd-queries"]
            assert _get(client, "inbox-test/fast") == ["test-loop"]
        assert inbox.status() == {"inline": 1, "threaded": 1, "handed_over": 0}


def test_a_loop_that_stops_pausing_does_not_strand_a_query(sessions, monkeypatch) -> None:
    monkeypatch.setattr(inbox_module, "IDLE_AFTER", 600.0)     # never blocks in recv()
    server, client = sessions
    with declared(server) as inbox:
        with Loop(inbox):
            time.sleep(0.1)
        # the loop stopped (a long stretch, a stall) and the inbox's thread is not blocked
        # in recv(): it answers on its own once no loop paused for SERVE_AFTER
        assert _get(client) == ["frischd-queries"]
        assert inbox.status() == {"inline": 0, "threaded": 1, "handed_over": 0}


def test_stop_ends_the_inbox_thread_blocked_in_recv(sessions) -> None:
    server, client = sessions
    inbox = QueryInbox(Recorder(), lambda q: True)
    inbox.declare(server, KEY)
    time.sleep(IDLE_AFTER + 0.2)
    t0 = time.monotonic()
    inbox.stop()
    assert not inbox._thread.is_alive() and time.monotonic() - t0 < 5
    assert _get(client) == []                    # no queryable any more: no reply
    inbox.poll()                                 # a loop's pause after stop: nothing


def test_a_handler_that_raises_leaves_the_inbox_answering(sessions, loops_only,
                                                          monkeypatch) -> None:
    server, client = sessions
    logged: list[str] = []
    monkeypatch.setattr(inbox_module.logs, "log", lambda event, *a, **kw: logged.append(event))
    ok = Recorder()

    def flaky(query: zenoh.Query) -> None:
        if str(query.key_expr).endswith("/bad"):
            with query:
                raise RuntimeError("bug")
        ok(query)

    with declared(server, flaky) as inbox, Loop(inbox):
        assert _get(client, "inbox-test/bad") == []     # no reply, zenoh's final only
        assert _get(client) == ["test-loop"]
    assert logged == ["internal_error"]


def test_the_loops_answer_queries_only_where_they_hold_no_session_lock() -> None:
    """Every pause of an ingest pass and of its publications (the points where a loop
    answers queries) comes with no session lock held: a handler there takes the lock of
    the session it answers for, and a lock of the loop's own would deadlock it."""
    d = Daemon(DaemonConfig(listen=[], id="inbox-locks"))
    names = [f"p/{i}" for i in range(80)]
    for name in names:
        d.registry.add(name, "bbrf", {"n": 3, "m": 20})
    sessions = [d.registry.get(n) for n in names]
    held: list[int] = []

    class Inbox:                               # records the locks held at each pause
        def poll(self) -> None:
            held.append(sum(s.lock.locked() for s in sessions))

    d.ingest.handoff.inbox = Inbox()           # type: ignore[assignment]

    class Z:                                   # the publisher's zenoh session, as a recorder
        def put(self, *a: object, **kw: object) -> None:
            pass

        def declare_publisher(self, *a: object, **kw: object) -> Z:
            return self

    d.publisher._z = Z()
    rng = np.random.default_rng(4)
    rows = estimators.get("bbrf").simulate({"n": 3, "m": 20}, 30, rng)
    batch = [(f"frisch/{n}/@samples", wire.encode_samples(rows[i:i + 1], seq=i, pub="t"))
             for i in range(30) for n in names]
    d.ingest.process(batch)
    assert d.registry.counters["samples"] == 30 * 80
    assert d.registry.counters["publications"] == 80        # the passes published each
    assert len(held) > 100 and max(held) == 0


class FakeQuery:
    def __init__(self, key: str) -> None:
        self.key_expr = key


def test_a_loop_answers_one_cheap_session_and_hands_over_wildcards_and_slow_ones() -> None:
    d = Daemon(DaemonConfig(listen=[], id="inbox-cheap"))
    for name in ("w/a", "w/b", "w/slow"):
        d.registry.add(name, "bbrf", {"n": 3, "m": 20})
    d.registry.get("w/slow").estimate_cost = 0.02          # timed at 20 ms
    cheap = d.queries.cheap_estimate
    assert cheap(FakeQuery("frisch/w/a/@estimate"))
    assert cheap(FakeQuery("frisch/w/none/@estimate"))     # no session: an empty reply
    assert not cheap(FakeQuery("frisch/w/*/@estimate"))    # a wildcard over three
    assert not cheap(FakeQuery("frisch/w/slow/@estimate"))
