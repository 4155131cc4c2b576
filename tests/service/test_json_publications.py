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


def test_json_publications_only_while_a_subscriber_matches():
    port = free_port()
    d = Daemon(DaemonConfig(id="json-pub", listen=[endpoint(port)],
                            publish_interval=0.02)).start()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint(port)]))
    conf.insert_json5("scouting/multicast/enabled", "false")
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
