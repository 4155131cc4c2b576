"""Hostile cases that need their own daemon: a slow session, config files, signals, restore."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.e2e.hostile.harness import (
    CONTROL,
    CONTROL_CFG,
    CONTROL_KIND,
    PREFIX,
    ROOT,
    Frischd,
    get,
    read_snapshot,
    simulate,
    write_snapshot,
)


# ====================================================================== slow session (3)
def test_slow_session_does_not_freeze_the_others(tmp_path) -> None:
    """frisch-pair n = 32 (legal today) with 600 rows: ~100 s of CPU per solve. Either the
    create is refused (a limit on configurations whose cost explodes), or the solve is
    budgeted: other sessions' queries answer in time and the daemon stops in time."""
    d = Frischd(tmp_path, "--publish-interval", "0.05").connect()
    try:
        d.create(CONTROL, CONTROL_KIND, CONTROL_CFG)
        d.feed(CONTROL, simulate(CONTROL_KIND, CONTROL_CFG, 100, 1), pub="ctl")
        replies = d.request("slow/pair", "create", {"v": 1, "kind": "frisch-pair",
                                                    "config": {"n": 32}})
        if replies[0].code != "limit_exceeded":
            assert replies[0].code == "ok"
            d.feed("slow/pair", simulate("frisch-pair", {"n": 32}, 600, 2))
            time.sleep(0.3)                                   # the publisher starts solving
            for _ in range(3):
                t0 = time.monotonic()
                est = d.request(CONTROL, "estimate", timeout=3.0)
                took = time.monotonic() - t0
                assert [r.code for r in est] == ["ok"] and took < 1.0, \
                    f"control @estimate: {[r.code for r in est]} after {took:.2f} s"
            t0 = time.monotonic()
            d.proc.send_signal(signal.SIGTERM)
            try:
                d.proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                pytest.fail("stopping took more than 10 s")
    finally:
        if d.proc.poll() is None:
            d.proc.kill()
            d.proc.wait(timeout=5)
        d.stop()


# ====================================================================== config (finding 5)
CONFIG_CASES = [
    ("history-string", '{"history": "100"}', "history"),
    ("publish-interval-string", '{"publish_interval": "0.1"}', "publish_interval"),
    ("publish-interval-nan", '{"publish_interval": NaN}', "publish_interval"),
    ("publish-interval-negative", '{"publish_interval": -1}', "publish_interval"),
    ("limits-list", '{"limits": [100]}', "limits"),
    ("id-int", '{"id": 42}', "id"),
    ("history-5.5", '{"history": 5.5}', "history"),
    ("snapshot-missing-directory", '{"snapshot": "/nonexistent-frisch/x/s.snapshot"}',
     "snapshot"),
    ("unknown-key", '{"histroy": 100}', "histroy"),
    ("limit-nan", '{"limits": {"max_sessions": NaN}}', "max_sessions"),
]


@pytest.mark.parametrize("text,word", [(t, w) for _, t, w in CONFIG_CASES],
                         ids=[i for i, _, _ in CONFIG_CASES])
def test_config_file(tmp_path, text: str, word: str) -> None:
    path = tmp_path / "frischd.json"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "frisch.service.main", "--no-listen",
                           "--config", str(path)], cwd=ROOT, capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("frischd: ") and word in proc.stderr, proc.stderr


def test_config_owns_one_string_is_one_key_expression(tmp_path) -> None:
    """``"owns": "**"`` is accepted as one key expression (not read character by character)."""
    path = tmp_path / "frischd.json"
    path.write_text('{"owns": "plant/**"}')
    d = Frischd(tmp_path, "--config", str(path), snapshot=False).connect()
    try:
        d.create("plant/a", "noisy-ar", {"n": 2})
        assert d.request("other/b", "create", {"v": 1, "kind": "noisy-ar"}, timeout=1.0) == []
        status = get(d.z, d.status_key)[0].body()  # type: ignore[arg-type]
        assert status["owns"] == ["plant/**"]
    finally:
        d.stop()


# ====================================================================== signals (finding 1)
@pytest.mark.parametrize("pattern", ["sigterm-x20", "sigint-sigterm-x20"])
def test_signal_burst(tmp_path, pattern: str) -> None:
    d = Frischd(tmp_path, "--publish-interval", "0.02").connect()
    try:
        d.create("sig/a", "noisy-ar", {"n": 2})
        d.feed("sig/a", simulate("noisy-ar", {"n": 2}, 200, 4))
        sigs = [signal.SIGTERM] * 20 if pattern == "sigterm-x20" else \
            [signal.SIGINT, signal.SIGTERM] * 10
        t0 = time.monotonic()
        for sig in sigs:
            os.kill(d.proc.pid, sig)
        try:
            rc = d.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            pytest.fail(f"frischd still running 10 s after {len(sigs)} signals")
        took = time.monotonic() - t0
    finally:
        d.stop()
    assert rc == 0, d.log_tail()
    assert took < 10.0
    assert d.snapshot is not None and d.snapshot.exists()
    recs = {r["name"]: r for r in read_snapshot(d.snapshot)["sessions"]}
    assert recs["sig/a"]["samples"] == 200


# ====================================================================== restore (finding 8)
@pytest.mark.parametrize("bad_name", ["ctl/*", "ctl/**", "a/@samples", "", "x" * 300],
                         ids=["ctl-star", "ctl-double-star", "channel-chunk", "empty",
                              "300-characters"])
def test_restore_checks_names(tmp_path, bad_name: str) -> None:
    """A snapshot record with an invalid session name is never a live session."""
    d = Frischd(tmp_path, "--publish-interval", "0").connect()
    d.create("ok/a", "noisy-ar", {"n": 2})
    d.feed("ok/a", simulate("noisy-ar", {"n": 2}, 50, 6))
    assert d.stop() == 0
    assert d.snapshot is not None
    doc = read_snapshot(d.snapshot)
    forged = dict(doc["sessions"][0])
    forged["name"] = bad_name
    doc["sessions"].append(forged)
    write_snapshot(d.snapshot, doc)
    # the same snapshot file, a new daemon
    args = ["--publish-interval", "0", "--snapshot", str(d.snapshot), "--snapshot-interval", "0"]
    d3 = Frischd(tmp_path, *args, snapshot=False).connect()
    try:
        assert d3.z is not None
        names = sorted(r.body()["name"] for r in get(d3.z, f"{PREFIX}/**/@config") if r.ok)
        assert names == ["ok/a"], names
        status = get(d3.z, d3.status_key)[0].body()
        assert status["sessions"] == 1
    finally:
        d3.stop()


