"""Issue 14, findings 7 and 8: every byte a session keeps is bounded and counted."""

from __future__ import annotations

import numpy as np

from frisch import estimators
from frisch.service import session as session_mod
from frisch.service.session import HistoryRing, Session


def _session(kind: str = "rls", **cfg) -> Session:
    cls = estimators.get(kind)
    cfg = {**cls.example_config(), **cfg}
    return Session("s", estimators.create(kind, **cfg), history=100)


def test_history_ring_is_bounded_by_encoded_bytes():
    ring = HistoryRing(100, max_bytes=64 * 1024)
    big = {"time": 1.0, "estimate": {"a": [0.5] * 2000}}        # ~18 KB encoded
    for _ in range(100):
        ring.append(big)
    assert ring.nbytes <= 64 * 1024 and 1 <= len(ring) <= 4
    assert list(ring)[-1] == big and ring.last(1) == [big]
    ring.append({"estimate": {"a": [0.5] * 20000}})             # larger than the bound: dropped
    assert ring.nbytes <= 64 * 1024
    ring.clear()
    assert ring.nbytes == 0 and len(ring) == 0


def test_history_ring_keeps_small_entries_by_count():
    ring = HistoryRing(5)
    for i in range(20):
        ring.append({"i": i})
    assert [e["i"] for e in ring] == [15, 16, 17, 18, 19]


def test_large_sessions_history_stays_within_its_byte_bound():
    sess = _session("frisch", n=64)
    rows = np.random.default_rng(1).standard_normal((200, 64))
    sess.ingest(rows, None, None)
    est = sess.current_estimate()
    for _ in range(200):
        sess.history.append({"time": 0.0, "estimate": est})
    assert sess.history.nbytes <= session_mod.HISTORY_BYTES
    assert sess.kept_bytes() >= sess.history.nbytes


def test_long_publisher_ids_are_refused():
    sess = _session()
    w = sess.estimator.width
    pub = "p" * (session_mod.MAX_PUB_BYTES + 1)
    assert sess.ingest(np.ones((2, w)), pub, 0) == (0, None)
    assert pub not in sess.publishers
    assert sess.errors == {"bad_pub": 1} and sess.stream["rejected"] == 2
    ok = "é" * (session_mod.MAX_PUB_BYTES // 2)                  # 256 bytes exactly
    assert sess.ingest(np.ones((2, w)), ok, 0) == (2, None) and ok in sess.publishers
    assert sess.kept_bytes() >= sess.state_bytes + len(ok)


def test_zero_row_messages_do_not_evict_a_real_publisher():
    sess = _session()
    w = sess.estimator.width
    rows = np.random.default_rng(2).standard_normal((10, w))
    assert sess.ingest(rows, "real", 0)[0] == 10
    for i in range(2 * sess.max_publishers):                   # rejected zero-row messages
        sess.ingest(np.zeros((0, w)), f"fresh-{i}", 0)
    assert list(sess.publishers) == ["real"]
    samples = sess.stream["samples"]
    assert sess.ingest(rows, "real", 0) == (0, None)           # its replay: not applied twice
    assert sess.stream["samples"] == samples and sess.stream["duplicates"] == 10


def test_history_counts_against_the_state_limits():
    from frisch.service.config import Limits
    from frisch.service.registry import Registry

    lim = Limits(max_state_bytes=40_000, max_total_state_bytes=60_000)
    reg = Registry("frisch", ["**"], lim, history=100)
    a = reg.add("a", "frisch", {"n": 8})
    b = reg.add("b", "frisch", {"n": 8})
    entry = {"time": 0.0, "estimate": {"x": [0.25] * 1000}}       # ~9 KB encoded
    for _ in range(50):
        a.history.append(entry)
        b.history.append(entry)
    # per session: state + history within max_state_bytes
    assert a.state_bytes + a.history.nbytes <= lim.max_state_bytes
    # together: every session's state and history within max_total_state_bytes
    total = reg.state_bytes + a.history.nbytes + b.history.nbytes
    assert total <= lim.max_total_state_bytes and reg.history_pool.used == total - reg.state_bytes
    assert len(b.history) >= 1                                      # b still keeps its newest
    reg.remove("a")
    assert reg.history_pool.used == b.history.nbytes


def test_refused_messages_leave_no_cyclic_garbage():
    """A refused message's error (its traceback holds the decoded message, here a 1 MiB
    publisher id) is freed when handled, not kept in a reference cycle until the GC runs:
    an interim version that yielded the errors from a generator kept 64 MiB per pass."""
    import gc

    from frisch import wire
    from frisch.service import Daemon, DaemonConfig

    d = Daemon(DaemonConfig(listen=[], id="gc-test"))
    d.registry.add("x", "noisy-ar", {"n": 2})
    payloads = [wire.encode_samples(np.array([[0.5]]), pub=f"{i:03d}" + "x" * 2**20, seq=0)
                for i in range(16)]
    gc.collect()
    gc.disable()
    try:
        d.ingest.process([("frisch/x/@samples", p) for p in payloads])
        assert gc.collect() == 0
    finally:
        gc.enable()
    assert d.registry.get("x").errors == {"bad_payload": 16}
