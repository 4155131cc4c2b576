"""frischd under a burst of SIGTERM/SIGINT (issue 14, finding 1).

The old handler called ``threading.Event.set()``; a second signal arriving
while the first handler held the Event's lock re-entered it and deadlocked,
so the daemon never stopped and never wrote its stop snapshot. The daemon
now only gets a byte on a wakeup pipe per signal. Each test starts a real
frischd with a snapshot path, gives it a session with rows (over a raw zenoh
session, no client code), sends a burst of signals and checks: it exits
within ``STOP_WITHIN`` seconds, with status 0, and the snapshot holds the rows.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

ROOT = Path(__file__).resolve().parents[2]
STOP_WITHIN = 10.0    # seconds from the first signal of the burst to the exit
BURST = 20
ROWS = 300


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def zsession(port: int) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    deadline = time.monotonic() + 15
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def request(z: zenoh.Session, key: str, body: dict | None = None) -> dict:
    payload = msgpack.packb(body, use_bin_type=True) if body is not None else None
    for reply in z.get(key, payload=payload, timeout=5.0):
        if reply.ok is not None:
            return msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
        raise AssertionError(msgpack.unpackb(reply.err.payload.to_bytes(), raw=False))
    raise AssertionError(f"no reply to {key}")


def start(tmp_path: Path, port: int) -> tuple[subprocess.Popen, Path, Path]:
    snap = tmp_path / "signals.snapshot"
    log = tmp_path / "frischd.log"
    cmd = [sys.executable, "-m", "frisch.service.main", "--id", f"sig-{port}",
           "--listen", f"tcp/127.0.0.1:{port}", "--snapshot", str(snap),
           "--snapshot-interval", "0", "--publish-interval", "0.02"]
    with open(log, "w") as fh:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=fh, stderr=fh)
    return proc, snap, log


def prepare(port: int) -> None:
    """One session, ROWS rows, acknowledged (the daemon's @stats counts them)."""
    with zsession(port) as z:
        deadline = time.monotonic() + 15
        while True:
            try:
                request(z, f"frisch/@daemon/sig-{port}/status")
                break
            except AssertionError:
                assert time.monotonic() < deadline, "frischd not ready"
                time.sleep(0.05)
        request(z, "frisch/sig/s/@create", {"v": 1, "kind": "noisy-ar", "config": {"n": 2}})
        rows = np.random.default_rng(1).standard_normal((ROWS, 1))
        z.put("frisch/sig/s/@samples", msgpack.packb(
            {"v": 1, "pub": "p", "seq": 0, "shape": [ROWS, 1], "data": rows.tobytes()},
            use_bin_type=True))
        deadline = time.monotonic() + 10
        while request(z, "frisch/sig/s/@stats")["samples"] < ROWS:
            assert time.monotonic() < deadline, "rows never applied"
            time.sleep(0.02)


def burst(pid: int, sigs: list[int]) -> None:
    for sig in sigs:
        os.kill(pid, sig)


def storm(proc: subprocess.Popen, seconds: float) -> int:
    """Signals back to back (SIGTERM and SIGINT) until the process exits or time is up."""
    sent = 0
    deadline = time.monotonic() + seconds
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            os.kill(proc.pid, signal.SIGTERM if sent % 2 else signal.SIGINT)
        except ProcessLookupError:
            break
        sent += 1
        if sent % 8 == 0:
            time.sleep(0.0002)
    return sent


@pytest.mark.parametrize("pattern", ["sigterm", "sigint", "mixed", "twice-spaced", "storm"])
def test_signal_burst_stops_in_bounded_time_and_writes_the_snapshot(tmp_path, pattern) -> None:
    port = free_port()
    proc, snap, log = start(tmp_path, port)
    try:
        prepare(port)
        sigs = {"sigterm": [signal.SIGTERM] * BURST, "sigint": [signal.SIGINT] * BURST,
                "mixed": [signal.SIGTERM, signal.SIGINT] * (BURST // 2),
                "twice-spaced": [signal.SIGTERM], "storm": []}[pattern]
        t0 = time.monotonic()
        burst(proc.pid, sigs)
        if pattern == "storm":              # signals keep coming during the whole stop
            assert storm(proc, STOP_WITHIN / 2) >= BURST
        if pattern == "twice-spaced":       # a second burst while the stop is under way
            time.sleep(0.05)
            burst(proc.pid, [signal.SIGINT, signal.SIGTERM] * (BURST // 2))
        try:
            rc = proc.wait(timeout=STOP_WITHIN)
        except subprocess.TimeoutExpired:
            pytest.fail(f"frischd still running {STOP_WITHIN}s after {len(sigs)} signals: "
                        f"{log.read_text()[-1500:]}")
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    assert rc == 0, log.read_text()[-1500:]
    assert took < STOP_WITHIN
    assert snap.exists(), f"no stop snapshot: {log.read_text()[-1500:]}"
    text = log.read_text()
    assert "Traceback" not in text, text[-2000:]
    assert "event=snapshot_written" in text and "reason=stop" in text
    # the snapshot holds the session and its rows (payload after header, length and crc)
    data = snap.read_bytes()
    assert data.startswith(b"FRISCHSNAP\n")
    doc = msgpack.unpackb(data[len(b"FRISCHSNAP\n") + 12:], raw=False, strict_map_key=False)
    recs = {r["name"]: r for r in doc["sessions"]}
    assert recs["sig/s"]["samples"] == ROWS


def test_in_process_main_restores_signal_handlers(tmp_path) -> None:
    """``main()`` run in a process (tests, embedding) leaves the handlers as it found them."""
    from frisch.service.main import stop_signals, wait_for_stop_signal

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with stop_signals() as rfd:
        for _ in range(50):
            os.kill(os.getpid(), signal.SIGINT)
        t0 = time.monotonic()
        assert wait_for_stop_signal(rfd) == signal.SIGINT
        assert time.monotonic() - t0 < 1.0
    assert {s: signal.getsignal(s) for s in before} == before
    assert signal.set_wakeup_fd(-1) == -1
