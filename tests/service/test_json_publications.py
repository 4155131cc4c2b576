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
