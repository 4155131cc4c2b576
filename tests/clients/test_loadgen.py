"""``frisch loadgen``: payload encoding, figure helpers, and smoke runs over real zenoh.

No timing assertions: the smoke runs check that nothing is lost and that
every figure is reported and finite.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from frisch import wire
from frisch.clients.loadgen import (
    Decimator,
    PayloadRing,
    assign,
    latency_summary,
    make_data,
    match_update_latency,
    resolve_config,
    ring_rows,
    session_names,
)

FRISCH = str(Path(sys.executable).parent / "frisch")
LATENCY_KEYS = ("p50", "p90", "p99", "p999", "max")


# ------------------------------------------------------------------ units
@pytest.mark.parametrize("rows", [1, 3, 100])
def test_payload_ring_decodes_like_wire_encode(rows: int) -> None:
    data = make_data("bbrf", resolve_config("bbrf", {}), ring_rows(rows), seed=1)
    ring = PayloadRing(data, rows, "pub-x")
    for slot, seq in ((0, 0), (5, 12345), (len(ring.prefixes) + 2, 2**40)):
        got_rows, pub, got_seq = wire.decode_samples(ring.message(slot, seq))
        k = slot % len(ring.prefixes)
        want = data[k * rows:(k + 1) * rows]
        ref_rows, ref_pub, ref_seq = wire.decode_samples(
            wire.encode_samples(want, pub="pub-x", seq=seq))
        assert pub == ref_pub == "pub-x"
        assert got_seq == ref_seq == seq
        np.testing.assert_array_equal(got_rows, ref_rows)


def test_make_data_has_the_kinds_width() -> None:
    from frisch import estimators

    for kind in estimators.kinds():
        cfg = resolve_config(kind, {})
        est = estimators.create(kind, **cfg)
        data = make_data(kind, cfg, 64, seed=0)
        assert data.shape == (64, est.width), kind


def test_latency_summary() -> None:
    empty = latency_summary([])
    assert empty["count"] == 0 and all(empty[k] is None for k in LATENCY_KEYS)
    s = latency_summary(np.arange(1, 1001) * 1e-3)       # 1..1000 ms
    assert s["count"] == 1000 and s["max"] == pytest.approx(1000.0)
    assert s["p50"] <= s["p90"] <= s["p99"] <= s["p999"] <= s["max"]


def test_match_update_latency_first_publication_that_includes_the_row() -> None:
    records = [("a", "p", 1, 0.0), ("a", "p", 5, 1.0), ("a", "p", 9, 2.0), ("b", "p", 1, 0.0)]
    arrivals = {("a", "p"): (np.array([0.5, 1.5, 2.5]), np.array([1, 6, 7]))}
    lat, unmatched = match_update_latency(records, arrivals)
    assert sorted(lat.tolist()) == [0.5, 0.5]           # seq_end 1 at 0.5, 5 at 1.5
    assert unmatched == 2                               # 9 never published, "b" never seen


def test_decimator_stays_bounded() -> None:
    d = Decimator(cap=100)
    for i in range(10_000):
        if d.offer():
            d.add(i)
    assert len(d.items) < 100 and d.items == sorted(d.items) and d.items[0] == 0


def test_assign_partitions_or_shares() -> None:
    names = session_names("x", 5)
    groups = assign(names, 2)
    assert sorted(n for g in groups for n in g) == names
    assert assign(names[:2], 3) == [[names[0]], [names[1]], [names[0]]]


# ------------------------------------------------------------------ smoke runs
def _finite(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _run(*args: str, timeout: float = 90.0) -> dict:
    proc = subprocess.run([FRISCH, "loadgen", *args, "--json"], capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


@pytest.mark.e2e
def test_loadgen_smoke_spawned_daemon_with_baseline() -> None:
    r = _run("--spawn-daemon", "--publish-interval", "0.05", "--duration", "2", "--rate", "200",
             "--sessions", "2", "--rows", "2", "--query-rate", "20", "--watchers", "2",
             "--baseline")
    assert r["lost"] == 0
    assert r["sent_samples"] == r["accounted_samples"] == 2 * r["sent_messages"] > 0
    assert r["daemon_rejected_samples"] == 0 and r["daemon_missing_samples"] == 0
    for key in ("messages_per_s", "samples_per_s", "accounted_samples_per_s",
                "daemon_cpu_percent", "daemon_rss_mb", "baseline_messages_per_s", "ratio",
                "create_sessions_per_s"):
        assert _finite(r[key]), (key, r[key])
    assert r["baseline_lost_messages"] == 0
    for key in ("query_latency_ms", "update_latency_ms"):
        assert r[key]["count"] > 0, key
        for p in LATENCY_KEYS:
            assert _finite(r[key][p]), (key, p, r[key][p])
    assert r["query_incomplete"] == 0 and r["query_errors"] == 0
    assert r["update_latency_unmatched"] == 0
    # latency from the intended send time is never below the time from the get call
    assert r["query_latency_ms"]["max"] >= r["query_service_ms"]["max"]
    assert isinstance(r["queries_missed"], int) and r["queries_missed"] >= 0
    for key in ("held_samples_per_s", "held_messages_per_s", "held_fraction"):
        assert _finite(r[key]), (key, r[key])
    assert r["baseline_query_latency_ms"]["count"] > 0 and r["baseline_replies_served"] == 1


@pytest.mark.e2e
def test_loadgen_create_only_against_a_running_daemon_cleans_up(daemon) -> None:
    proc, client = daemon
    r = _run("--connect", proc.endpoint, "--create-only", "--sessions", "30",
             "--name-prefix", "lg-test")
    assert r["sessions"] == 30 and _finite(r["create_sessions_per_s"])
    # the daemon reports its pid and host in its status, so CPU and RSS are measured
    assert r["daemon_pid"] == proc.proc.pid and r["daemon_pid_source"]
    assert _finite(r["daemon_rss_mb"])
    assert client.list("lg-test/**") == {}                        # deleted at the end


@pytest.mark.e2e
def test_loadgen_query_connect_sends_the_queries_elsewhere(daemon) -> None:
    # a zenoh peer of its own, not connected to the daemon, answers the estimate queries:
    # only --query-connect can make them reach it (everything else goes to the daemon)
    import threading

    import zenoh

    from frisch.clients import zenoh_config
    from tests.e2e_support import endpoint, free_port

    proc, _client = daemon
    front = endpoint(free_port())
    answered = [0]
    lock = threading.Lock()

    def answer(query: zenoh.Query) -> None:
        with query:
            with lock:
                answered[0] += 1
            query.reply(query.key_expr, b"front")

    with zenoh.open(zenoh_config(mode="peer", listen=[front])) as z:
        q = z.declare_queryable("frisch/**/@estimate", answer)
        r = _run("--connect", proc.endpoint, "--query-connect", front, "--sessions", "2",
                 "--duration", "1.5", "--rate", "100", "--query-rate", "20", "--watchers", "0",
                 "--name-prefix", "lg-front")
        q.undeclare()
    assert r["query_connect"] == front and r["lost"] == 0
    assert r["queries"] > 0 and r["query_incomplete"] == 0 and r["query_errors"] == 0
    assert answered[0] >= r["queries"]          # every timed query (and the warm-up) came here


@pytest.mark.e2e
def test_loadgen_scenario_with_a_raw_queryable_baseline() -> None:
    # a tiny wildcard-idle: the preset with its flags overridden; no timing assertions
    proc = subprocess.run([FRISCH, "loadgen", "--scenario", "wildcard-idle", "--spawn-daemon",
                           "--duration", "1.5", "--sessions", "12", "--rate", "60",
                           "--query-rate", "10", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode in (0, 1), proc.stderr[-3000:]      # 1: a target missed
    res = json.loads(proc.stdout)
    assert res["scenario"] == "wildcard-idle" and set(res["runs"]) == {""}
    r = res["runs"][""]
    assert r["sessions"] == 12 and r["lost"] == 0 and r["query_incomplete"] == 0
    assert r["baseline_replies_served"] == 12 and r["baseline_query_incomplete"] == 0
    assert r["baseline_query_latency_ms"]["count"] > 0
    for key in ("query_latency_ms", "query_service_ms"):
        assert r[key]["count"] == r["queries"] > 0
    assert _finite(r["query_p99_ratio"]) and _finite(r["held_messages_per_s"])
    assert all(c["measured"] != "-" for c in res["checks"])
    assert any(c["check"].startswith("query p99 / raw") for c in res["checks"])
