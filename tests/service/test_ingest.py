"""The samples hot path (service/ingest.py): grouping, fallback, back-pressure."""

from __future__ import annotations

import numpy as np
import zenoh

from frisch import estimators, wire
from frisch.estimators.checks import assert_close, assert_same_state
from frisch.service import Daemon, DaemonConfig
from frisch.service import ingest as ingest_module
from frisch.service.ingest import PUBLISH_EVERY, TextPayload
from tests.e2e_support import running_daemon

KEY = "frisch/g/x/@samples"


def _daemon() -> Daemon:
    d = Daemon(DaemonConfig(listen=[], id="ingest-test"))
    d.registry.add("g/x", "bbrf", {"n": 3, "m": 20})
    return d


def _rows(n: int, seed: int) -> np.ndarray:
    return estimators.get("bbrf").simulate({"n": 3, "m": 20}, n, np.random.default_rng(seed))


def test_grouped_messages_equal_one_update_and_a_bad_one_is_isolated():
    d = _daemon()
    rows = _rows(400, 1)
    batch = []
    for i in range(40):
        chunk = rows[10 * i:10 * i + 10]
        if i == 17:
            chunk = chunk.copy()
            chunk[3, 1] = np.nan                 # one bad message in the middle
        batch.append((KEY, wire.encode_samples(chunk, pub="p", seq=10 * i)))
    batch.append((KEY, wire.encode_samples(np.ones((2, 4)), pub="p", seq=400)))  # wrong width
    batch.append((KEY, b"\x92\x01"))                                            # not a map
    batch.append(("frisch/g/nobody/@samples", wire.encode_samples(rows[:3])))
    d.ingest.process(batch)
    sess = d.registry.get("g/x")
    st = sess.stream
    assert st["samples"] == 390 and st["rejected"] == 12
    assert sess.errors == {"non_finite": 1, "bad_width": 1, "bad_payload": 1}
    assert d.registry.error_codes["unknown_session"] == 1
    assert sess.publishers["p"] == 402
    ref = estimators.create("bbrf", n=3, m=20)
    ref.update(np.vstack([rows[:170], rows[180:]]))
    assert_close(sess.estimator.estimate(), ref.estimate())


def test_replays_and_overlaps_inside_one_group():
    d = _daemon()
    rows = _rows(100, 2)
    msgs = [(0, 40), (20, 60), (20, 60), (70, 100)]    # overlap, full replay, gap of 10
    d.ingest.process([(KEY, wire.encode_samples(rows[a:b], pub="q", seq=a)) for a, b in msgs])
    sess = d.registry.get("g/x")
    st = sess.stream
    assert (st["samples"], st["duplicates"], st["missing"]) == (90, 60, 10)
    ref = estimators.create("bbrf", n=3, m=20)
    ref.update(np.vstack([rows[:60], rows[70:]]))
    assert_close(sess.estimator.estimate(), ref.estimate())


def test_backpressure_bounds_the_queue_and_loses_nothing(tmp_path):
    """A 1-byte pending limit: every worker pass takes one message and the rest wait in
    zenoh's channel; BLOCK publishers slow down and nothing is lost."""
    with running_daemon("--limit", "max_pending_bytes=1", tmp_path=tmp_path) as (_, c):
        c.create("bp/one", "frisch", n=3)
        rows = _rows(6_000, 3)
        c.feed("bp/one", rows, batch=10, timeout=120)        # 600 messages of 10 rows
        st = c.stats("bp/one")["bp/one"]["stream"]
        status = c.status()[0]
    assert st["samples"] == 6_000 and st["missing"] == 0 and st["errors"] == 0
    assert status["ingest"]["pending_bytes"] == 0
    assert status["ingest"]["passes"] == 600              # one message per pass
    assert 1 <= status["ingest"]["backpressure_waits"] < 600


def _stream_of_one_pass_cases(rows: np.ndarray) -> list[tuple[str, bytes]]:
    """Runs, broken runs and everything that must fall back, for one session's key."""
    out: list[tuple[str, bytes]] = []
    seq = 0
    for i in range(60):                        # 1-row run; seq widens at 128
        out.append((KEY, wire.encode_samples(rows[i:i + 1], pub="p", seq=seq)))
        seq += 1
    out.append((KEY, wire.encode_samples(rows[60:62], pub="q", seq=0)))  # second publisher
    for i in range(62, 200, 2):                # 2-row run, interleaved with replays below
        out.append((KEY, wire.encode_samples(rows[i:i + 2], pub="p", seq=i - 2)))
    out.append((KEY, wire.encode_samples(rows[100:104], pub="p", seq=98)))   # replay
    bad = rows[200:202].copy()
    bad[1, 2] = np.inf
    out.append((KEY, wire.encode_samples(bad, pub="p", seq=198)))           # refused rows
    out += [(KEY, wire.encode_samples(rows[i:i + 2], pub="p", seq=i - 2))
            for i in range(202, 300, 2)]
    out.append((KEY, wire.encode_samples(rows[300:302], pub="p", seq=400)))  # a gap of 102
    out.append((KEY, b'{"rows": [[1, 2, 3]], "pub": "j", "seq": 0}'))        # JSON text
    return out


def test_a_pass_of_runs_equals_message_by_message_passes():
    """One pass (runs decoded at once) leaves exactly the state of one pass per message."""
    rows = _rows(302, 7)
    batch = _stream_of_one_pass_cases(rows)
    one, many = _daemon(), _daemon()
    one.ingest.process(batch)
    for item in batch:
        many.ingest.process([item])
    a, b = one.registry.get("g/x"), many.registry.get("g/x")
    assert a.stream == b.stream and a.errors == b.errors
    assert dict(a.publishers) == dict(b.publishers)
    assert a.stream["messages"] == len(batch) and a.errors == {"non_finite": 1}
    assert_same_state(a.estimator.state(), b.estimator.state())
    assert one.registry.counters == many.registry.counters
    assert one.ingest.run_messages >= 100 and many.ingest.run_messages == 0


def test_a_shard_subscribes_only_to_the_names_it_owns():
    """owns = plant-a/** and plant-b/line-1: two samples subscribers, and a sample for
    another shard's name never reaches this daemon (it used to be pulled and dropped)."""
    import time

    from tests.e2e_support import connect_client, endpoint, free_port

    ep = endpoint(free_port())
    d = Daemon(DaemonConfig(listen=[ep], id="shard-test", owns=["plant-a/**", "plant-b/line-1"],
                            publish_interval=0)).start()
    try:
        assert d.registry.samples_keys() == ["frisch/plant-a/**/@samples",
                                             "frisch/plant-b/line-1/@samples"]
        c = connect_client(ep)
        try:
            c.create("plant-a/x", "bbrf", n=3, m=20)
            c.create("plant-b/line-1", "bbrf", n=3, m=20)
            foreign = wire.encode_samples(np.ones((5, 3)), pub="f", seq=0)
            for _ in range(20):
                c.z.put(wire.channel_key("frisch", "plant-b/line-2", "samples"), foreign)
            c.feed("plant-a/x", _rows(40, 3), batch=20)
            c.feed("plant-b/line-1", _rows(30, 4), batch=30)
            deadline = time.monotonic() + 10
            while (c.stats("plant-b/line-1")["plant-b/line-1"]["samples"] < 30
                   or c.stats("plant-a/x")["plant-a/x"]["samples"] < 40):
                assert time.monotonic() < deadline
                time.sleep(0.02)
            own = sum(len(wire.encode_samples(np.ones((r, 3)), pub=c.pub_id, seq=s))
                      for r, s in ((20, 0), (20, 20), (30, 0)))
            assert d.ingest.bytes_in == own                        # none of the 20 foreign
            assert d.registry.counters["messages"] == 3
        finally:
            c.close()
    finally:
        d.stop()


def _many_sessions(stack: int = 32) -> Daemon:
    d = Daemon(DaemonConfig(listen=[], id="ingest-stack", stacked_updates=stack))
    for i in range(40):                                   # more than one STACK of bbrf
        d.registry.add(f"s/{i}", "bbrf", {"n": 3, "m": 20, "demean": i % 2 == 1})
    d.registry.add("s/rls", "rls", {"na": 2, "nb": 2})
    return d


def test_a_pass_over_many_sessions_equals_one_pass_per_session(monkeypatch):
    """bbrf sessions of a pass are updated in stacked calls (``update_many``): the same
    states, counters and errors as one pass per session, refused messages isolated."""
    batch: list[tuple[str, bytes]] = []
    for i in range(40):
        rows = _rows(90, 100 + i)
        key = f"frisch/s/{i}/@samples"
        for n, j in enumerate(range(0, 90, 1 + i % 7)):
            part = rows[j:j + 1 + i % 7].copy()
            if i in (3, 35) and n == 2:
                part[0, 0] = np.nan                       # one bad message in a group
            batch.append((key, wire.encode_samples(part, pub="p", seq=j)))
        if i == 8:
            batch.append((key, wire.encode_samples(np.ones((2, 4)), pub="p", seq=90)))
    batch.append(("frisch/s/rls/@samples", wire.encode_samples(np.ones((3, 2)), pub="r", seq=0)))
    calls: list[str] = []
    original = estimators.get("bbrf")._update
    monkeypatch.setattr(estimators.get("bbrf"), "_update",
                        lambda self, x: calls.append("one") or original(self, x))
    one, each, alone = _many_sessions(), _many_sessions(), _many_sessions(stack=1)
    one.ingest.process(batch)
    # one by one: only the good messages of the two groups with a bad one (23 and 90)
    assert len(calls) == 22 + 89
    calls.clear()
    alone.ingest.process(batch)               # stacked_updates=1: one update per session
    assert len(calls) == 40 - 2 + 22 + 89
    for name in [f"s/{i}" for i in range(40)] + ["s/rls"]:
        key = f"frisch/{name}/@samples"
        each.ingest.process([item for item in batch if item[0] == key])
    for name in [f"s/{i}" for i in range(40)] + ["s/rls"]:
        a, b, c = one.registry.get(name), each.registry.get(name), alone.registry.get(name)
        assert a.stream == b.stream == c.stream and a.errors == b.errors == c.errors, name
        assert_same_state(a.estimator.state(), b.estimator.state(), name)
        assert_same_state(a.estimator.state(), c.estimator.state(), name)
    assert one.registry.get("s/3").errors == {"non_finite": 1}
    assert one.registry.get("s/8").errors == {"bad_width": 1}
    assert one.registry.counters == each.registry.counters


def test_a_long_pass_is_published_a_slice_of_sessions_at_a_time():
    """``after_pass`` gets the sessions a pass updated ``PUBLISH_EVERY`` at a time, each
    slice as soon as it is updated (the later sessions still untouched), so at most that
    many wait with new samples and no publication."""
    d = Daemon(DaemonConfig(listen=[], id="ingest-slices"))
    count = 2 * PUBLISH_EVERY + 5
    for i in range(count):
        d.registry.add(f"s/{i}", "bbrf", {"n": 3, "m": 20})
    rows = _rows(25, 3)
    seen: list[tuple[int, int]] = []

    def after_pass(updated):
        later = [d.registry.get(f"s/{i}").version for i in range(count)]
        seen.append((len(updated), sum(v > 0 for v in later)))

    d.ingest.after_pass = after_pass
    d.ingest.process([(f"frisch/s/{i}/@samples", wire.encode_samples(rows, pub="p", seq=0))
                      for i in range(count)])
    assert seen == [(PUBLISH_EVERY, PUBLISH_EVERY), (PUBLISH_EVERY, 2 * PUBLISH_EVERY),
                    (5, count)]


class _Sample:
    """What ``IngestWorker._pull`` reads of a ``zenoh.Sample``, built from real zenoh types."""

    def __init__(self, key: str, data: bytes, encoding: zenoh.Encoding = zenoh.Encoding.ZENOH_BYTES
                 ) -> None:
        self.key_expr = zenoh.KeyExpr(key)
        self.payload = zenoh.ZBytes(data)
        self.encoding = encoding


class _Channel:
    """A ``FifoChannel``'s ``try_recv``: the samples in order, then None, or closed (raises)."""

    def __init__(self, samples: list[_Sample], closed: bool = False) -> None:
        self.samples = list(samples)
        self.closed = closed

    def try_recv(self) -> _Sample | None:
        if self.samples:
            return self.samples.pop(0)
        if self.closed:
            raise zenoh.ZError("channel closed")
        return None


def test_pull_keeps_bounds_order_carry_and_rotation(monkeypatch):
    monkeypatch.setattr(ingest_module, "MAX_DRAIN", 40)
    d = _daemon()
    d.registry.add("g/y", "bbrf", {"n": 3, "m": 20})
    w = d.ingest
    rows = _rows(60, 7)
    a = [_Sample(KEY, wire.encode_samples(rows[i:i + 1], pub="a", seq=i)) for i in range(50)]
    other = "frisch/g/y/@samples"
    b = [_Sample(other, wire.encode_samples(rows[i:i + 1], pub="b", seq=i)) for i in range(10)]
    text = _Sample(other, b'{"rows": [[1.5, 2.5, 3.5]]}', zenoh.Encoding.APPLICATION_JSON)
    w._sources = [_Channel(a), _Channel(b + [text]), _Channel([], closed=True)]
    assert w._pull() is True                      # 40 taken, the 41st carried
    assert len(w.queue) == 40 and w.waits == 1 and w.pending() == 41
    assert [p for _, p in w.queue] == [s.payload.to_bytes() for s in a[:40]]
    assert all(isinstance(k, zenoh.KeyExpr) and k == KEY for k, _ in w.queue)
    assert w.bytes_in == sum(len(p) for _, p in w.queue)
    w.queue.clear()
    w.bytes_out = w.bytes_in
    assert w._pull() is False                     # the carried one first, then the rest
    got = list(w.queue)
    first = [s.payload.to_bytes() for s in b] + [text.payload.to_bytes()]
    # the pass started with the channel after the first (rotation), the carry before it
    assert [p for _, p in got] == [a[40].payload.to_bytes()] + first + [
        s.payload.to_bytes() for s in a[41:]]
    assert type(got[11][1]) is TextPayload and got[11][1].encoding == "application/json"
    assert len(w._sources) == 2                   # the closed channel is dropped
    # the pulled KeyExpr keys give the same state as str keys
    ref = _daemon()
    ref.registry.add("g/y", "bbrf", {"n": 3, "m": 20})
    ref.ingest.process([(str(k), p) for k, p in got])
    w.process(got)
    for name in ("g/x", "g/y"):
        mine, theirs = w.registry.get(name), ref.registry.get(name)
        assert_same_state(mine.estimator.state(), theirs.estimator.state())
        assert mine.stream == theirs.stream and mine.errors == theirs.errors
    assert w.registry.get("g/x").stream["samples"] == 10     # the second pass's
    assert w.registry.get("g/y").stream["samples"] == 11     # the JSON row too


def test_pull_stops_at_the_byte_budget_but_takes_one_message():
    d = _daemon()
    w = d.ingest
    big = [_Sample(KEY, wire.encode_samples(_rows(30, 8), pub="p", seq=30 * i)) for i in range(3)]
    w.max_pending_bytes = len(big[0].payload.to_bytes()) // 2    # smaller than one message
    w._sources = [_Channel(big)]
    assert w._pull() is True and len(w.queue) == 1 and w.waits == 1   # always one
    assert w._pull() is True and len(w.queue) == 1 and w.waits == 2   # nothing fits: carried
    w.queue.clear()
    w.bytes_out = w.bytes_in
    assert w._pull() is True and len(w.queue) == 1
    assert w.queue[0][1] == big[1].payload.to_bytes()
