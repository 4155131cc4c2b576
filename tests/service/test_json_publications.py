"""``@estimate/json`` publications (service/publisher.py): sent only while someone subscribes."""

from __future__ import annotations

import json
import time

import numpy as np
import zenoh

from frisch import estimators, wire
from frisch.service import Daemon, DaemonConfig
from tests.e2e_support import endpoint, free_port


def _feed(d: Daemon, seed: int) -> None:
    rows = estimators.get("bbrf").simulate({"n": 3, "m": 20}, 40, np.random.default_rng(seed))
    d.ingest.process([("frisch/j/x/@samples", wire.encode_samples(rows))])


def _until(cond, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def _started(daemon_id: str) -> tuple[Daemon, zenoh.Config]:
    """A daemon publishing every 20 ms on a free loopback port, and a client config for it."""
    port = free_port()
    d = Daemon(DaemonConfig(id=daemon_id, listen=[endpoint(port)],
                            publish_interval=0.02)).start()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint(port)]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return d, conf


def test_json_publications_only_while_a_subscriber_matches():
    d, conf = _started("json-pub")
    try:
        d.registry.add("j/x", "bbrf", {"n": 3, "m": 20})
        d.registry.add("j/quiet", "bbrf", {"n": 3, "m": 20})
        _feed(d, 1)
        assert _until(lambda: d.registry.counters["publications"] >= 1)
        time.sleep(0.1)
        assert d.publisher.json_publications == 0 and d.publisher._json == {}
        with zenoh.open(conf) as z:
            got: list = []
            sub = z.declare_subscriber("frisch/j/x/@estimate/json", lambda s: got.append(
                (str(s.encoding), s.payload.to_bytes())))
            time.sleep(0.3)
            for seed in range(2, 40):
                _feed(d, seed)
                if _until(lambda: bool(got), 0.2):
                    break
            assert got and got[0][0] == wire.JSON_ENCODING
            body = json.loads(got[0][1])
            assert body["name"] == "j/x" and body["estimate"]["samples"] >= 80
            assert "j/quiet" not in d.publisher._json       # never published while watched
            sub.undeclare()
            time.sleep(0.3)
            _feed(d, 99)
            assert _until(lambda: d.publisher._json == {})   # undeclared when nobody listens
            n = d.publisher.json_publications
            _feed(d, 100)
            time.sleep(0.2)
            assert d.publisher.json_publications == n
    finally:
        d.stop()


def test_an_ingest_pass_publishes_cheap_sessions_and_leaves_slow_ones_to_the_thread():
    """The pass publishes what it updated, but never solves a slow estimate (or one of a
    kind not yet timed and without a batched solve) itself: that would stall ingest for
    every session. The publisher's own thread publishes those."""
    d = Daemon(DaemonConfig(id="pub-pass", listen=[endpoint(free_port())],
                            publish_interval=5.0)).start()     # its loop: first pass at 1.25 s
    try:
        rls_cfg = estimators.get("rls").example_config()
        fast = d.registry.add("p/fast", "bbrf", {"n": 3, "m": 20})
        slow = d.registry.add("p/slow", "bbrf", {"n": 3, "m": 20})
        untimed = d.registry.add("p/rls", "rls", rls_cfg)
        slow.estimate_cost = 0.5                  # as if its last solve had taken 0.5 s
        rng = np.random.default_rng(3)
        rows = estimators.get("bbrf").simulate({"n": 3, "m": 20}, 40, rng)
        rls_rows = estimators.get("rls").simulate(rls_cfg, 40, rng)
        d.ingest.process([("frisch/p/fast/@samples", wire.encode_samples(rows)),
                          ("frisch/p/slow/@samples", wire.encode_samples(rows)),
                          ("frisch/p/rls/@samples", wire.encode_samples(rls_rows))])
        assert fast.published_version == fast.version == 1      # by the pass itself
        assert slow.published_version != slow.version
        assert untimed.published_version != untimed.version
        assert _until(lambda: slow.published_version == slow.version
                      and untimed.published_version == untimed.version)
    finally:
        d.stop()


def test_declared_estimate_publishers_are_bounded_and_every_session_still_publishes(
        monkeypatch):
    """Past MAX_DECLARED (and DECLARE_PER_PASS new ones a pass) a session publishes by a
    session put: subscribers get the same samples; a deleted session's publisher goes."""
    from frisch.service import publisher as publisher_module
    monkeypatch.setattr(publisher_module, "MAX_DECLARED", 3)
    monkeypatch.setattr(publisher_module, "DECLARE_PER_PASS", 2)
    monkeypatch.setattr(publisher_module, "PRUNE_EVERY", 1)
    d, conf = _started("pub-bound")
    names = [f"b/s{i}" for i in range(5)]
    rows = estimators.get("bbrf").simulate({"n": 3, "m": 20}, 40, np.random.default_rng(7))
    try:
        with zenoh.open(conf) as z:
            got: dict[str, str] = {}
            sub = z.declare_subscriber("frisch/b/*/@estimate", lambda s: got.setdefault(
                str(s.key_expr), str(s.encoding)))
            time.sleep(0.3)
            for name in names:
                d.registry.add(name, "bbrf", {"n": 3, "m": 20})
            d.ingest.process([(f"frisch/{n}/@samples", wire.encode_samples(rows))
                              for n in names])        # one pass publishes all five
            assert _until(lambda: len(got) == 5)
            assert set(got.values()) == {wire.MSGPACK_ENCODING}
            assert len(d.publisher._pubs) == 2       # this pass could declare two
            d.ingest.process([(f"frisch/{n}/@samples", wire.encode_samples(rows))
                              for n in names])
            assert _until(lambda: len(d.publisher._pubs) == 3)   # and never past three
            declared = sorted(d.publisher._pubs)
            d.registry.remove(declared[0])
            assert _until(lambda: declared[0] not in d.publisher._pubs)
            sub.undeclare()
    finally:
        d.stop()
    assert d.publisher._pubs == {}
