"""``@estimate`` queries answered by the loops at their pauses (service/inbox.py).

Real zenoh sessions on 127.0.0.1: one holds the inbox's queryable, another
sends the queries.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator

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

    def first(self, client: zenoh.Session) -> None:
        """The first query after idle: the inbox's thread was blocked in recv() and takes
        it (as a callback would); then it sees the loop running and leaves the rest."""
        assert _get(client) in (["frischd-queries"], ["test-loop"])

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(10)


def test_a_running_loop_answers_the_query_at_its_pause(sessions) -> None:
    server, client = sessions
    handler = Recorder()
    inbox = QueryInbox(handler, lambda q: True)
    inbox.declare(server, KEY)
    try:
        time.sleep(0.3)
        with Loop(inbox) as loop:
            loop.first(client)
            for _ in range(5):
                assert _get(client) == ["test-loop"]
        assert inbox.status()["inline"] >= 5 and inbox.status()["threaded"] <= 1
    finally:
        inbox.stop()


def test_with_no_loop_running_the_inbox_thread_answers(sessions) -> None:
    server, client = sessions
    handler = Recorder()
    inbox = QueryInbox(handler, lambda q: True)
    inbox.declare(server, KEY)
    try:
        time.sleep(IDLE_AFTER + 0.3)        # nobody paused: the thread waits in recv()
        assert _get(client) == ["frischd-queries"]
        assert _get(client, "inbox-test/b/c") == ["frischd-queries"]
        assert inbox.status() == {"inline": 0, "threaded": 2, "handed_over": 0}
    finally:
        inbox.stop()


def test_a_slow_query_is_handed_to_the_inbox_thread_not_answered_by_the_loop(sessions) -> None:
    server, client = sessions
    handler = Recorder()
    inbox = QueryInbox(handler, lambda q: not str(q.key_expr).endswith("/slow"))
    inbox.declare(server, KEY)
    try:
        time.sleep(0.3)
        with Loop(inbox) as loop:
            loop.first(client)
            before = inbox.status()
            assert _get(client, "inbox-test/slow") == ["frischd-queries"]
            assert _get(client, "inbox-test/fast") == ["test-loop"]
        after = inbox.status()
        assert after["threaded"] - before["threaded"] == 1
        assert after["inline"] - before["inline"] == 1
    finally:
        inbox.stop()


def test_a_loop_that_stops_pausing_does_not_strand_a_query(sessions) -> None:
    server, client = sessions
    handler = Recorder()
    inbox = QueryInbox(handler, lambda q: True)
    inbox.declare(server, KEY)
    try:
        time.sleep(0.3)
        with Loop(inbox) as loop:
            loop.first(client)
            assert _get(client) == ["test-loop"]
        # the loop just stopped (a long stretch, a stall): the inbox thread is not blocked
        # in recv() yet, and answers within its own period
        assert _get(client) == ["frischd-queries"]
    finally:
        inbox.stop()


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


def test_a_handler_that_raises_leaves_the_inbox_answering(sessions, monkeypatch) -> None:
    server, client = sessions
    logged: list[str] = []
    monkeypatch.setattr(inbox_module.logs, "log", lambda event, *a, **kw: logged.append(event))
    ok = Recorder()

    def flaky(query: zenoh.Query) -> None:
        if str(query.key_expr).endswith("/bad"):
            with query:
                raise RuntimeError("bug")
        ok(query)

    inbox = QueryInbox(flaky, lambda q: True)
    inbox.declare(server, KEY)
    try:
        time.sleep(0.3)
        with Loop(inbox) as loop:
            loop.first(client)
            assert _get(client, "inbox-test/bad") == []     # no reply, zenoh's final only
            assert _get(client) == ["test-loop"]
        assert logged == ["internal_error"]
    finally:
        inbox.stop()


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
    d.ingest.handoff.poll = lambda: held.append(sum(s.lock.locked() for s in sessions))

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
