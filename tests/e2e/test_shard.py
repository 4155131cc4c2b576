"""Sharding: two daemons with disjoint key expressions behind one zenoh router.

The daemons run the exact commands of docker/compose.yaml's shard-a and
shard-b (router address, snapshot path and metrics port swapped for the
test's). One wildcard get gathers both shards' sessions; each sample reaches
only its owner; a create for a name nobody owns is a clear ``not_owned`` error.
"""

from __future__ import annotations

import json
import re
import time
import urllib.request

import numpy as np
import pytest
import zenoh

from frisch import estimators, wire
from frisch.clients.client import FrischError
from frisch.service import snapshot
from tests.e2e.test_shard_docker import compose
from tests.e2e_support import DaemonProcess, connect_client, endpoint, free_port

KIND = "noisy-ar"


def router(port: int) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint(port)]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def compose_command(service: str, router_ep: str, tmp_path, metrics_port: int) -> list[str]:
    cmd = list(compose()["services"][service]["command"])
    out = []
    for arg in cmd:
        if arg == "tcp/router:7447":
            arg = router_ep
        elif arg.startswith("/data/"):
            arg = str(tmp_path / arg.rsplit("/", 1)[1])
        elif arg == "0.0.0.0:9464":
            arg = f"127.0.0.1:{metrics_port}"
        out.append(arg)
    assert "0.0.0.0" not in " ".join(out)
    return out


def test_two_shards_share_the_key_space(tmp_path) -> None:
    rport = free_port()
    rng = np.random.default_rng(21)
    sim = estimators.get(KIND).simulate
    with router(rport):
        c = connect_client(endpoint(rport))
        procs: dict[str, DaemonProcess] = {}
        mports = {}
        try:
            for name in ("shard-a", "shard-b"):
                mports[name] = free_port()
                cmd = compose_command(name, endpoint(rport), tmp_path, mports[name])
                procs[name] = DaemonProcess(*cmd, listen=False, daemon_id=name,
                                            log_path=tmp_path / f"{name}.log")
            for p in procs.values():
                p.wait_ready(c)
            deadline = time.monotonic() + 10             # tokens follow the status queryable
            while c.alive() != ["shard-a", "shard-b"]:
                assert time.monotonic() < deadline, c.alive()
                time.sleep(0.01)

            made = {}
            for name in ("plant-a/line-1", "plant-a/line-2", "plant-b/line-1"):
                made[name] = c.create(name, KIND, n=2)["daemon"]
            assert made == {"plant-a/line-1": "shard-a", "plant-a/line-2": "shard-a",
                            "plant-b/line-1": "shard-b"}
            with pytest.raises(FrischError) as info:
                c.create("plant-c/line-1", KIND, n=2)
            assert info.value.code == "not_owned"
            assert "plant-c/line-1" in info.value.message and "shard-a" in info.value.message
            for op in (c.delete, c.reset):
                with pytest.raises(FrischError) as info:
                    op("plant-c/line-1")
                assert info.value.code == "not_owned"
            # the owner's own error still comes through
            with pytest.raises(FrischError) as info:
                c.create("plant-b/line-1", KIND, n=2)
            assert info.value.code == "exists"

            rows = {n: sim({"n": 2}, 150 + 50 * i, rng) for i, n in enumerate(made)}
            for n, r in rows.items():
                c.feed(n, r, batch=50)
            got = c.get("**")
            assert {n: g["daemon"] for n, g in got.items()} == made
            assert {n: g["estimate"]["samples"] for n, g in got.items()} == \
                {n: r.shape[0] for n, r in rows.items()}
            assert set(c.get("plant-a/**")) == {"plant-a/line-1", "plant-a/line-2"}
            assert set(c.config("*/line-1")) == {"plant-a/line-1", "plant-b/line-1"}

            # samples for a name nobody owns: nobody counts them as its own
            c.z.put(wire.channel_key("frisch", "plant-c/line-1", "samples"),
                    wire.encode_samples(np.ones((3, 1))))
            c.feed("plant-b/line-1", rows["plant-b/line-1"][:10], batch=10)   # flush
            status = {s["id"]: s for s in c.status()}
            assert set(status) == {"shard-a", "shard-b"}
            assert status["shard-a"]["sessions"] == 2 and status["shard-b"]["sessions"] == 1
            assert status["shard-a"]["counters"]["messages"] == 3 + 4      # 150/50 + 200/50 rows
            assert status["shard-b"]["counters"]["messages"] == 5 + 1
            assert status["shard-a"]["counters"]["samples"] == 350
            assert status["shard-b"]["counters"]["samples"] == 260
            assert status["shard-a"]["error_codes"] == {}
            assert status["shard-b"]["error_codes"] == {"exists": 1}
            # each saw 3 requests for plant-c and 2 creates of the other shard's names
            for s in status.values():
                assert s["counters"]["not_owned"] == 5
            assert status["shard-a"]["owns"] == ["plant-a/**"]

            # each shard's metrics endpoint counts only its own sessions
            for name, want in (("shard-a", 2), ("shard-b", 1)):
                url = f"http://127.0.0.1:{mports[name]}/metrics"
                with urllib.request.urlopen(url, timeout=5) as resp:
                    text = resp.read().decode()
                assert re.search(rf"^frisch_sessions {want}(\.0)?$", text, re.M), text
                assert f'frisch_info{{daemon="{name}",mode="client",prefix="frisch"}} 1' in text

            # SIGTERM: each shard writes its own snapshot, holding only its sessions
            for p in procs.values():
                assert p.stop() == 0
            for name, want in (("shard-a", {"plant-a/line-1", "plant-a/line-2"}),
                               ("shard-b", {"plant-b/line-1"})):
                doc = snapshot.read_snapshot(str(tmp_path / f"{name}.snapshot"))
                assert {r["name"] for r in doc["sessions"]} == want
            with pytest.raises(FrischError) as info:
                c.create("plant-a/line-9", KIND, n=2)
            assert info.value.code == "no_daemon"
        finally:
            for p in procs.values():
                p.stop()
            c.close()
