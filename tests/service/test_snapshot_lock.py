"""Snapshot paths held by one daemon only, temporary files cleaned up on a failed write,
and restore applying the name checks of create."""

from __future__ import annotations

import errno
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from frisch import estimators
from frisch.service import Daemon, DaemonConfig, snapshot
from tests.e2e_support import ROOT, DaemonProcess, connect_client

KIND = "noisy-ar"
CFG = {"n": 2, "q": 3}


def daemon(path: Path, daemon_id: str) -> Daemon:
    return Daemon(DaemonConfig(id=daemon_id, listen=[], snapshot=str(path),
                               snapshot_interval=0))


def rows(n: int, seed: int) -> np.ndarray:
    return estimators.get(KIND).simulate(CFG, n, np.random.default_rng(seed))


def test_a_second_daemon_on_the_same_path_refuses_to_start(tmp_path) -> None:
    path = tmp_path / "s.snapshot"
    first = daemon(path, "lock-1").start()
    try:
        second = daemon(path, "lock-2")
        with pytest.raises(snapshot.SnapshotLocked, match="in use by another daemon"):
            second.start()
        assert second.zsession is None                # refused before zenoh opened
        assert (tmp_path / "s.snapshot.lock").read_text().strip().isdigit()
    finally:
        first.stop()
    # released on stop: the path can be taken again
    third = daemon(path, "lock-3").start()
    third.stop()


def test_frischd_on_a_held_path_exits_2_with_a_clear_message(tmp_path) -> None:
    path = tmp_path / "held.snapshot"
    first = DaemonProcess("--snapshot", str(path), "--snapshot-interval", "0")
    try:
        with connect_client(first.endpoint) as c:
            first.wait_ready(c)
        out = subprocess.run([sys.executable, "-m", "frisch.service.main", "--no-listen",
                              "--id", "lock-second", "--snapshot", str(path)],
                             cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert out.returncode == 2, out.stderr
        assert "in use by another daemon" in out.stderr
        assert f"pid {first.proc.pid}" in out.stderr
        assert str(path) in out.stderr
    finally:
        assert first.stop() == 0


def test_a_failed_write_removes_its_temporary_file(tmp_path, monkeypatch) -> None:
    path = tmp_path / "s.snapshot"
    d = daemon(path, "lock-tmp")
    d.registry.add("a", KIND, CFG).ingest(rows(50, 1), "p", 0)
    d.snapshots.write()
    before = path.read_bytes()
    for target in ("fsync", "write"):
        def boom(*_a, _t=target):
            raise OSError(errno.ENOSPC, f"No space left on device ({_t})")

        monkeypatch.setattr(snapshot.os, target, boom)
        with pytest.raises(OSError, match="No space left"):
            d.snapshots.write()
        monkeypatch.undo()
        assert sorted(p.name for p in tmp_path.iterdir()) == ["s.snapshot"], target
        assert path.read_bytes() == before
    assert d.snapshots.failures == 2


def test_restore_applies_the_name_checks_of_create(tmp_path) -> None:
    path = tmp_path / "s.snapshot"
    d = daemon(path, "lock-names")
    d.registry.add("good/x", KIND, CFG).ingest(rows(40, 2), "p", 0)
    d.snapshots.write()
    doc = snapshot.read_snapshot(str(path))
    good = doc["sessions"][0]
    bad_names = ["ctl/*", "a/**", "x/@estimate", "", "a//b", "$*"]
    doc["sessions"] += [{**good, "name": name} for name in bad_names]
    doc["sessions"].append({**good, "name": 5})
    doc["sessions"].append("not a record")
    path.write_bytes(snapshot.encode_file(doc))

    d2 = daemon(path, "lock-names-2")
    restored = d2.snapshots.restore()
    assert d2.registry.names() == ["good/x"]
    assert restored["sessions"] == 1 and restored["carried"] == len(bad_names) + 2
    reasons = restored["carried_reasons"]
    assert all(reasons[name] == "bad_name" for name in bad_names)
    assert reasons["5"] == "bad_record" and reasons["None"] == "bad_record"
    # carried along, verbatim, into the next snapshot
    d2.snapshots.write()
    again = snapshot.read_snapshot(str(path))
    assert sorted(str(r.get("name")) if isinstance(r, dict) else r for r in again["carried"]) \
        == sorted([*bad_names, "5", "not a record"])
    assert d2.snapshots.status()["snapshot"]["carried"] == len(bad_names) + 2


def test_restore_applies_the_limits_of_create(tmp_path) -> None:
    """A record whose config a create would refuse under this daemon's limits is carried."""
    path = tmp_path / "s.snapshot"
    d = daemon(path, "lock-limits")
    d.registry.add("wide/x", "frisch", {"n": 3}).ingest(np.ones((4, 3)) + np.eye(4, 3), "p", 0)
    d.registry.add("ok/y", KIND, CFG).ingest(rows(40, 3), "p", 0)
    d.snapshots.write()
    small = Daemon(DaemonConfig(id="lock-limits-2", listen=[], snapshot=str(path),
                                snapshot_interval=0))
    small.cfg.limits.max_width = 2
    small.registry.limits.max_width = 2
    restored = small.snapshots.restore()
    assert small.registry.names() == ["ok/y"]
    assert restored["carried_reasons"] == {"wide/x": "limit_exceeded"}
