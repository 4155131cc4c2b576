"""Snapshots: exact state, exact gap after a crash, atomic files.

The end-to-end test runs frischd behind a zenoh router (a Python session in
router mode), feeds it, asks for a snapshot, feeds more, ``kill -9``s it,
restarts it on the same snapshot file and keeps feeding: the restored state
equals a reference run's state at the snapshot point bit for bit, and the
reported ``missing`` count equals the rows sent between the snapshot and the
kill.
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from frisch import estimators, wire
from frisch.service import Daemon, DaemonConfig, snapshot
from frisch.service.main import main as frischd_main
from tests.e2e_support import DaemonProcess, connect_client, endpoint, free_port

KIND = "noisy-ar"
CFG = {"n": 2, "q": 3}
BATCH = 40


def simulate(n: int, seed: int) -> np.ndarray:
    return estimators.get(KIND).simulate(CFG, n, np.random.default_rng(seed))


def batches(rows: np.ndarray) -> Iterator[np.ndarray]:
    for start in range(0, rows.shape[0], BATCH):
        yield rows[start:start + BATCH]


def reference(*parts: np.ndarray) -> estimators.Estimator:
    """The state a daemon reaches applying these rows one message at a time."""
    est = estimators.create(KIND, **CFG)
    for rows in parts:
        for b in batches(rows):
            est.update(b)
    return est


def same_state(a: dict, b: dict) -> bool:
    return wire.encode(a) == wire.encode(b)


def router(port: int) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint(port)]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def offline_daemon(path: Path, owns: list[str] | None = None) -> Daemon:
    cfg = DaemonConfig(id="snap-unit", listen=[], snapshot=str(path), snapshot_interval=0,
                       owns=owns or ["**"])
    return Daemon(cfg)


# ------------------------------------------------------------------ unit
def test_write_restore_round_trip_is_exact(tmp_path) -> None:
    path = tmp_path / "state.snapshot"
    d = offline_daemon(path)
    rows = simulate(400, 1)
    for i, name in enumerate(("plant-a/x", "plant-a/y", "plant-b/z")):
        sess = d.registry.add(name, KIND, CFG)
        for b in batches(rows[: 100 * (i + 1)]):
            assert sess.ingest(b, "pub-1", sess.publishers.get("pub-1", 0))[1] is None
        sess.ingest(rows[:5], "pub-2", 10)          # 10 rows missing for pub-2
        sess.ingest(rows[:5], "pub-2", 12)          # 3 duplicates
    info = d.snapshots.write("test")
    assert info["sessions"] == 3 and info["bytes"] == path.stat().st_size
    assert oct(path.stat().st_mode & 0o777) == "0o600"
    assert [p.name for p in tmp_path.iterdir()] == ["state.snapshot"]   # no temp file left

    d2 = offline_daemon(path)
    restored = d2.snapshots.restore()
    assert restored["sessions"] == 3 and restored["carried"] == 0
    for s1 in d.registry:
        s2 = d2.registry.get(s1.name)
        assert same_state(s1.estimator.state(), s2.estimator.state())
        assert s1.estimator.estimate() == s2.estimator.estimate()
        assert s2.stream == s1.stream and s2.stream["missing"] == 10
        assert s2.stream["duplicates"] == 3
        assert list(s2.publishers.items()) == list(s1.publishers.items())
        assert s2.version == s1.version and s2.created == s1.created
        assert s2.published_version != s2.version          # republished once
    # the restored sessions keep counting where they were
    s2 = d2.registry.get("plant-a/x")
    pos = s2.publishers["pub-1"]
    s2.ingest(rows[:7], "pub-1", pos + 20)
    assert s2.stream["missing"] == 10 + 20
    assert s2.publishers["pub-1"] == pos + 27


def test_records_not_restorable_are_carried_not_lost(tmp_path) -> None:
    path = tmp_path / "s.snapshot"
    d = offline_daemon(path)
    for name in ("plant-a/x", "plant-b/y"):
        d.registry.add(name, KIND, CFG).ingest(simulate(60, 2), "p", 0)
    d.snapshots.write()
    shard = offline_daemon(path, owns=["plant-a/**"])
    assert shard.snapshots.restore() == {**shard.snapshots.restored, "sessions": 1, "carried": 1}
    assert shard.registry.names() == ["plant-a/x"]
    shard.snapshots.write()                               # the carried record goes along
    full = offline_daemon(path)
    full.snapshots.restore()
    assert sorted(full.registry.names()) == ["plant-a/x", "plant-b/y"]
    assert same_state(full.registry.get("plant-b/y").estimator.state(),
                      d.registry.get("plant-b/y").estimator.state())


def test_state_of_another_layout_is_carried_not_restored(tmp_path, monkeypatch) -> None:
    """A build whose kind reads a different ``state_version`` refuses the old state by name,
    keeps the record, and a build that reads it restores it later."""
    path = tmp_path / "s.snapshot"
    d = offline_daemon(path)
    d.registry.add("plant-a/x", KIND, CFG).ingest(simulate(60, 2), "p", 0)
    d.snapshots.write()
    cls = estimators.get(KIND)
    monkeypatch.setattr(cls, "state_version", cls.state_version + 1)
    newer = offline_daemon(path)
    assert newer.snapshots.restore()["carried"] == 1
    assert len(newer.registry) == 0
    newer.snapshots.write()                               # the record goes along
    monkeypatch.undo()
    again = offline_daemon(path)
    assert again.snapshots.restore()["sessions"] == 1
    assert same_state(again.registry.get("plant-a/x").estimator.state(),
                      d.registry.get("plant-a/x").estimator.state())


def test_unreadable_snapshot_refuses_to_start(tmp_path, capsys) -> None:
    path = tmp_path / "s.snapshot"
    d = offline_daemon(path)
    d.registry.add("a", KIND, CFG)
    d.snapshots.write()
    good = path.read_bytes()
    for bad, message in ((good[:-3], "truncated"), (good[:12], "truncated snapshot header"),
                         (b"hello" + good[5:], "bad header"),
                         (good[:-1] + bytes([good[-1] ^ 1]), "checksum")):
        path.write_bytes(bad)
        with pytest.raises(snapshot.SnapshotError, match=message):
            offline_daemon(path).snapshots.restore()
    # frischd exits non-zero instead of overwriting the data with an empty snapshot
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        rc = frischd_main(["--no-listen", "--id", "snap-bad", "--snapshot", str(path)])
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    assert rc == 1
    assert "snapshot" in capsys.readouterr().err
    assert path.read_bytes() == good[:-1] + bytes([good[-1] ^ 1])


def test_failed_write_keeps_the_previous_snapshot(tmp_path, monkeypatch) -> None:
    path = tmp_path / "s.snapshot"
    d = offline_daemon(path)
    d.registry.add("a", KIND, CFG).ingest(simulate(50, 3), "p", 0)
    d.snapshots.write()
    before = path.read_bytes()
    d.registry.get("a").ingest(simulate(50, 4), "p", 50)

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(snapshot.os, "replace", boom)
    with pytest.raises(OSError):
        d.snapshots.write()
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.snapshot"]
    assert d.snapshots.failures == 1 and "disk full" in d.snapshots.status()["snapshot"][
        "last_error"]


def test_periodic_snapshots_and_status(tmp_path) -> None:
    path = tmp_path / "p.snapshot"
    ep = endpoint(free_port())
    d = Daemon(DaemonConfig(id="snap-periodic", listen=[ep], snapshot=str(path),
                            snapshot_interval=0.1)).start()
    c = connect_client(ep)
    try:
        c.create("p/a", KIND, **CFG)
        c.feed("p/a", simulate(120, 5), batch=BATCH)
        deadline = time.monotonic() + 10
        while (d.snapshots.last.get("samples") or {}).get("p/a") != 120:
            assert time.monotonic() < deadline, "no periodic snapshot with the rows"
            time.sleep(0.02)
        st = c.status()[0]
        assert st["snapshot"]["count"] >= 1 and st["snapshot"]["failures"] == 0
        assert 0 <= st["snapshot"]["age"] < 60
        assert st["snapshot"]["path"] == str(path)
    finally:
        c.close()
        d.stop()
    doc = snapshot.read_snapshot(str(path))              # the one written on stop
    (rec,) = doc["sessions"]
    assert rec["samples"] == 120
    assert same_state(snapshot.record_state(rec), reference(simulate(120, 5)).state())


# ------------------------------------------------------------- end to end
def test_kill_9_restore_reports_the_exact_gap(tmp_path) -> None:
    snap = tmp_path / "frischd.snapshot"
    rport = free_port()
    args = ("--mode", "client", "--connect", endpoint(rport), "--snapshot", str(snap),
            "--snapshot-interval", "3600", "--publish-interval", "0.05")
    daemon_id = f"snap-e2e-{os.getpid()}"
    r1, r2, r3 = simulate(600, 11), simulate(360, 12), simulate(480, 13)
    with router(rport):
        c = connect_client(endpoint(rport))
        procs: list[DaemonProcess] = []

        def start(log: str) -> DaemonProcess:
            p = DaemonProcess(*args, listen=False, daemon_id=daemon_id,
                              log_path=tmp_path / log)
            procs.append(p)
            p.wait_ready(c)
            return p

        try:
            p1 = start("run1.log")
            c.create("line/flow", KIND, **CFG)
            c.create("line/other", KIND, n=2)
            c.feed("line/other", simulate(90, 14), batch=30)
            for b in batches(r1):                        # one message, one update
                c.feed("line/flow", b, batch=BATCH)
            snap_key = wire.daemon_key("frisch", daemon_id, "snapshot")
            (info,) = c.request(snap_key)
            assert info["samples"] == {"line/flow": 600, "line/other": 90}
            at_snapshot = c.estimate("line/flow")
            for b in batches(r2):                        # acknowledged, then lost
                c.feed("line/flow", b, batch=BATCH)
            assert c.stats("line/flow")["line/flow"]["samples"] == 960
            p1.kill()
            assert p1.proc.returncode == -signal.SIGKILL

            # the file holds exactly the reference state at the snapshot point
            doc = snapshot.read_snapshot(str(snap))
            rec = {r["name"]: r for r in doc["sessions"]}["line/flow"]
            ref1 = reference(r1)
            assert same_state(snapshot.record_state(rec), ref1.state())
            assert rec["publishers"] == [[c.pub_id, 600]]

            start("run2.log")
            got = c.stats("line/flow")["line/flow"]
            assert got["samples"] == 600 and got["stream"]["publishers"] == {c.pub_id: 600}
            restored = c.estimate("line/flow")
            assert restored["samples"] == 600
            ref_est = ref1.estimate()
            assert {k: v for k, v in restored.items() if k != "stream"} == ref_est
            assert {k: v for k, v in at_snapshot.items() if k != "stream"} == ref_est
            assert c.stats("line/other")["line/other"]["samples"] == 90

            for b in batches(r3):                        # the same client keeps feeding
                c.feed("line/flow", b, batch=BATCH)
            stream = c.stats("line/flow")["line/flow"]["stream"]
            assert stream["missing"] == r2.shape[0] == 360
            assert stream["samples"] == 600 + 480 and stream["duplicates"] == 0
            final = c.estimate("line/flow")
            ref13 = reference(r1, r3)
            assert {k: v for k, v in final.items() if k != "stream"} == ref13.estimate()

            # SIGTERM writes a last snapshot; a third start has everything
            assert procs[-1].stop() == 0
            start("run3.log")
            again = c.stats("line/flow")["line/flow"]["stream"]
            assert again["samples"] == 1080 and again["missing"] == 360
            rec3 = {r["name"]: r for r in snapshot.read_snapshot(str(snap))["sessions"]}
            assert same_state(snapshot.record_state(rec3["line/flow"]), ref13.state())
            log2 = (tmp_path / "run2.log").read_text()
            assert "event=snapshot_restored" in log2 and "sessions=2" in log2
        finally:
            for p in procs:
                p.stop()
            c.close()
