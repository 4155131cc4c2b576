"""Active-active replicas: two daemons with the same key expressions.

Both subscribe to the same reliable sample stream through a zenoh router and
hold the same state; the client takes one answer per session. One replica is
``kill -9``ed mid-stream: the other answers within a 1 s query timeout, its
liveliness token shows who is alive, and its final state equals a reference
run (the rows applied one message at a time, as a single daemon applies a
paced stream) bit for bit.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import zenoh

from frisch import estimators, wire
from frisch.clients.client import Client
from frisch.service import snapshot
from tests.e2e_support import DaemonProcess, connect_client, endpoint, free_port

KIND = "noisy-ar"
CFG = {"n": 2, "q": 2}
NAME = "rep/line-1/flow"
BATCH = 25


def router(port: int) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint(port)]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def positions(c: Client, name: str, timeout: float = 5.0) -> dict[str, int]:
    """{daemon id: this client's row position} from every replica that answers."""
    out = {}
    for r in c.request(wire.channel_key(c.prefix, name, "stats"), timeout=timeout):
        out[r["daemon"]] = r["stream"]["publishers"].get(c.pub_id, 0)
    return out


def feed_acked_by(c: Client, name: str, rows: np.ndarray, replicas: set[str]) -> None:
    """Publish one message and wait until every replica in ``replicas`` has applied it."""
    c.feed(name, rows, batch=rows.shape[0], wait=False)
    target = c.sent_rows(name)
    deadline = time.monotonic() + 10
    while True:
        pos = positions(c, name)
        if all(pos.get(r, -1) >= target for r in replicas):
            return
        assert time.monotonic() < deadline, f"replicas {pos} did not reach {target}"
        time.sleep(0.002)


def test_kill_one_replica_mid_stream(tmp_path) -> None:
    rport = free_port()
    rows = estimators.get(KIND).simulate(CFG, 1500, np.random.default_rng(31))
    chunks = [rows[i:i + BATCH] for i in range(0, rows.shape[0], BATCH)]
    kill_at = len(chunks) // 2
    with router(rport):
        c = connect_client(endpoint(rport), timeout=5.0)
        alive_events: list[tuple[float, str, str]] = []
        lock = threading.Lock()

        def on_token(sample: zenoh.Sample) -> None:
            with lock:
                alive_events.append((time.monotonic(), str(sample.kind), str(sample.key_expr)))

        watcher = c.z.liveliness().declare_subscriber("frisch/@daemon/**", on_token,
                                                      history=True)
        procs: dict[str, DaemonProcess] = {}
        try:
            for rid in ("replica-a", "replica-b"):
                procs[rid] = DaemonProcess(
                    "--mode", "client", "--connect", endpoint(rport), "--snapshot",
                    str(tmp_path / f"{rid}.snapshot"), "--snapshot-interval", "0",
                    "--publish-interval", "0.05", listen=False, daemon_id=rid,
                    log_path=tmp_path / f"{rid}.log")
            for p in procs.values():
                p.wait_ready(c)
            deadline = time.monotonic() + 10             # tokens follow the status queryable
            while c.alive() != ["replica-a", "replica-b"]:
                assert time.monotonic() < deadline, c.alive()
                time.sleep(0.01)

            created = c.request(wire.channel_key("frisch", NAME, "create"),
                                {"v": 1, "kind": KIND, "config": CFG})
            assert sorted(r["daemon"] for r in created) == ["replica-a", "replica-b"]
            reference = estimators.create(KIND, **CFG)
            for chunk in chunks:
                reference.update(chunk)
            both = {"replica-a", "replica-b"}
            warm = len(chunks) // 3
            for chunk in chunks[:warm]:
                feed_acked_by(c, NAME, chunk, both)
            at_warm = estimators.create(KIND, **CFG)
            for chunk in chunks[:warm]:
                at_warm.update(chunk)
            answers = c.request(wire.channel_key("frisch", NAME, "estimate"))
            assert len(answers) == 2
            a, b = ({k: v for k, v in r["estimate"].items() if k != "stream"}
                    for r in sorted(answers, key=lambda r: r["daemon"]))
            assert a == b == at_warm.estimate()             # the same state on both
            assert len(c.get(NAME)) == 1                    # one answer per session

            # a feeder keeps publishing (each message acked by replica-b) and a querier
            # keeps asking while replica-a is killed in the middle of the stream
            log: list[tuple[float, float, list[str]]] = []
            ends: list[float] = []
            fed = [warm]
            stop = threading.Event()
            errors: list[BaseException] = []

            def feed_loop() -> None:
                try:
                    for chunk in chunks[warm:]:
                        feed_acked_by(c, NAME, chunk, {"replica-b"})
                        fed[0] += 1
                except BaseException as exc:  # reported by the main thread
                    errors.append(exc)

            def query_loop() -> None:
                # t1: the first answer; who: every daemon that answered. A query that zenoh
                # routed to replica-a just before the router saw it die stays open until its
                # timeout (zenoh gets no final from a dead queryable), so the end of the
                # query is not "answering": the first answer is.
                key = wire.channel_key("frisch", NAME, "estimate")
                for _ in range(10_000):
                    if stop.is_set():
                        return
                    t0 = time.monotonic()
                    first = None
                    who = []
                    for reply in c.z.get(key, timeout=1.0,
                                         consolidation=zenoh.ConsolidationMode.NONE):
                        if reply.ok is not None:
                            first = time.monotonic() if first is None else first
                            who.append(wire.decode(reply.ok.payload.to_bytes())["daemon"])
                    ended = time.monotonic()
                    log.append((t0, first if first is not None else ended, sorted(who)))
                    ends.append(ended - t0)

            threads = [threading.Thread(target=feed_loop), threading.Thread(target=query_loop)]
            for t in threads:
                t.start()
            deadline = time.monotonic() + 30
            while fed[0] < kill_at and not errors:
                assert time.monotonic() < deadline, "feeder stalled"
                time.sleep(0.001)
            t_kill = time.monotonic()
            procs["replica-a"].proc.kill()                 # SIGKILL, no goodbye
            procs["replica-a"].proc.wait(timeout=10)
            threads[0].join(timeout=60)
            stop.set()
            threads[1].join(timeout=10)
            assert not errors, errors
            assert fed[0] == len(chunks)
            after = [(t0, t1, who) for t0, t1, who in log if t1 > t_kill]
            assert after and all(who for _, _, who in after), "a query got no answer"
            slow = [(round(t0 - t_kill, 4), round(t1 - t0, 4), who)
                    for t0, t1, who in after if t1 - t0 >= 1.0]
            assert not slow, slow                        # answered within one second
            survivor = [t1 for _, t1, who in after if who == ["replica-b"]]
            assert survivor, after
            t_answer = survivor[0]
            worst = max(t1 - t0 for t0, t1, _ in after)
            deadline = time.monotonic() + 5
            while c.alive() != ["replica-b"]:
                assert time.monotonic() < deadline, "replica-a's token did not go away"
                time.sleep(0.01)
            with lock:
                gone = [t for t, kind, key in alive_events
                        if kind == "SampleKind.DELETE" and key.endswith("replica-a/alive")]
            assert gone, alive_events
            print(f"\nfailover: {len(after)} queries after kill -9, slowest {1000 * worst:.1f} ms;"
                  f" first answered by replica-b alone {1000 * (t_answer - t_kill):.1f} ms after"
                  f" the kill; liveliness DELETE after {1000 * (gone[0] - t_kill):.1f} ms;"
                  f" {sum(e >= 0.9 for e in ends)} queries stayed open until their timeout")

            est = c.get(NAME)[NAME]
            assert est["daemon"] == "replica-b"
            assert est["estimate"]["samples"] == rows.shape[0]
            assert {k: v for k, v in est["estimate"].items() if k != "stream"} == \
                reference.estimate()
            stream = est["estimate"]["stream"]
            assert stream["missing"] == 0 and stream["duplicates"] == 0
            assert stream["samples"] == rows.shape[0]
            # bit for bit: the survivor's snapshot holds the reference state
            (info,) = c.request(wire.daemon_key("frisch", "replica-b", "snapshot"))
            assert info["samples"] == {NAME: rows.shape[0]}
            doc = snapshot.read_snapshot(str(tmp_path / "replica-b.snapshot"))
            (rec,) = doc["sessions"]
            assert wire.encode(snapshot.record_state(rec)) == wire.encode(reference.state())
        finally:
            watcher.undeclare()
            for p in procs.values():
                p.stop()
            c.close()


def test_loadgen_against_active_active_replicas(tmp_path) -> None:
    """Two replicas answer every create; loadgen counts sessions, not replies, and
    accounts every row."""
    import subprocess
    import sys
    from pathlib import Path

    rport = free_port()
    with router(rport):
        c = connect_client(endpoint(rport), timeout=5.0)
        procs = [DaemonProcess("--mode", "client", "--connect", endpoint(rport),
                               listen=False, daemon_id=rid, log_path=tmp_path / f"{rid}.log")
                 for rid in ("rep-a", "rep-b")]
        try:
            for p in procs:
                p.wait_ready(c)
            frisch = str(Path(sys.executable).parent / "frisch")
            run = subprocess.run(
                [frisch, "loadgen", "--connect", endpoint(rport), "--sessions", "3",
                 "--rows", "10", "--rate", "300", "--duration", "1", "--watchers", "0",
                 "--json"], capture_output=True, text=True, timeout=120)
            assert run.returncode == 0, run.stderr[-2000:]
            out = json.loads(run.stdout)
            assert out["create_replies"] == 6                  # both replicas created all 3
            assert out["sent_samples"] > 0 and out["lost"] == 0
            assert out["accounted_samples"] == out["sent_samples"]
            assert c.list() == {}                              # loadgen deleted its sessions
        finally:
            for p in procs:
                p.stop()
            c.close()
