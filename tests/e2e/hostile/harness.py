"""The hostile suite's harness: a raw zenoh client, a frischd process, the control checks."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import zenoh

from frisch import estimators

ROOT = Path(__file__).resolve().parents[3]
SECURITY = ROOT / "docker" / "security"
PREFIX = "frisch"
SNAP_HEADER = b"FRISCHSNAP\n"
MAX_SEQ = 2**53                     # the wire's bound (wire/codec.py)
CONTROL = "ctl/control"
CONTROL_KIND, CONTROL_CFG = "noisy-ar", {"n": 2}
RSS_GROWTH_LIMIT = 48 * 2**20       # per case
REPLY_LIMIT = 4 * 2**20             # any reply of any case
STATE_LIMIT = 2_000_000             # --limit max_state_bytes of the shared daemon
CLEAR_CODES = {"bad_payload", "bad_version", "bad_shape", "bad_width", "non_finite",
               "empty_batch", "too_many_rows", "too_large", "degenerate", "bad_rows",
               "unknown_session", "unknown_kind", "invalid_config", "exists", "bad_name",
               "limit_exceeded", "bad_parameter", "bad_seq"}


# ====================================================================== plumbing
def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def unpack(data: bytes) -> Any:
    return msgpack.unpackb(data, raw=False, strict_map_key=False)


def samples_raw(rows: np.ndarray, **fields: Any) -> bytes:
    rows = np.ascontiguousarray(np.atleast_2d(rows), dtype="<f8")
    return pack({"v": 1, **fields, "shape": list(rows.shape), "data": rows.tobytes()})


def samples_rows(rows: Any, **fields: Any) -> bytes:
    return pack({"v": 1, **fields, "rows": rows})


def open_session(endpoint: str, extra: dict[str, Any] | None = None) -> zenoh.Session:
    import json

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    for key, value in (extra or {}).items():
        conf.insert_json5(key, json.dumps(value))
    return zenoh.open(conf)


@dataclass
class Reply:
    ok: bool
    payload: bytes
    key: str = ""

    @property
    def code(self) -> str:
        if self.ok:
            return "ok"
        try:
            return str(unpack(self.payload).get("code"))
        except Exception:
            return "undecodable"

    def body(self) -> Any:
        return unpack(self.payload)


def get(z: zenoh.Session, selector: str, payload: bytes | None = None,
        timeout: float = 5.0) -> list[Reply]:
    out = []
    for r in z.get(selector, payload=payload, timeout=timeout,
                   consolidation=zenoh.ConsolidationMode.NONE):
        if r.ok is not None:
            out.append(Reply(True, r.ok.payload.to_bytes(), str(r.ok.key_expr)))
        else:
            out.append(Reply(False, r.err.payload.to_bytes()))
    return out


def wait_for(pred: Callable[[], Any], timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out ({timeout}s) waiting for {what}")
        time.sleep(0.01)


def rss_bytes(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


def read_snapshot(path: Path) -> dict[str, Any]:
    data = path.read_bytes()
    assert data.startswith(SNAP_HEADER)
    head = len(SNAP_HEADER) + 12
    size = int.from_bytes(data[len(SNAP_HEADER):len(SNAP_HEADER) + 8], "little")
    payload = data[head:]
    assert len(payload) == size
    return unpack(payload)


def write_snapshot(path: Path, doc: dict[str, Any]) -> None:
    payload = pack(doc)
    path.write_bytes(SNAP_HEADER + len(payload).to_bytes(8, "little")
                     + zlib.crc32(payload).to_bytes(4, "little") + payload)


class Frischd:
    """A frischd subprocess on a free loopback port, with a raw zenoh session."""

    def __init__(self, tmp: Path, *args: str, snapshot: bool = True, zconf: dict | None = None,
                 listen: str | None = None) -> None:
        self.port = free_port()
        self.endpoint = listen or f"tcp/127.0.0.1:{self.port}"
        self.id = f"hostile-{os.getpid()}-{self.port}"
        self.tmp = tmp
        self.snapshot = tmp / f"{self.id}.snapshot" if snapshot else None
        self.log = tmp / f"{self.id}.log"
        cmd = [sys.executable, "-m", "frisch.service.main", "--id", self.id,
               "--listen", self.endpoint, *args]
        if self.snapshot is not None:
            cmd += ["--snapshot", str(self.snapshot), "--snapshot-interval", "0"]
        self._fh = open(self.log, "w")  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=self._fh, stderr=self._fh)
        self.z: zenoh.Session | None = None
        self.zconf = zconf

    def connect(self, timeout: float = 20.0) -> Frischd:
        deadline = time.monotonic() + timeout
        while True:
            assert self.proc.poll() is None, f"frischd exited: {self.log_tail()}"
            try:
                if self.z is None:
                    self.z = open_session(self.endpoint, self.zconf)
                if any(r.ok for r in get(self.z, self.status_key, timeout=1.0)):
                    return self
            except zenoh.ZError:
                pass
            assert time.monotonic() < deadline, f"frischd not ready: {self.log_tail()}"
            time.sleep(0.05)

    @property
    def status_key(self) -> str:
        return f"{PREFIX}/@daemon/{self.id}/status"

    def log_tail(self, n: int = 3000) -> str:
        try:
            return self.log.read_text()[-n:]
        except OSError:
            return ""

    def alive(self) -> bool:
        if self.proc.poll() is not None:
            return False
        assert self.z is not None
        return any(r.ok for r in get(self.z, self.status_key, timeout=3.0))

    def stop(self, timeout: float = 15.0) -> int | None:
        if self.z is not None:
            with contextlib.suppress(Exception):
                self.z.close()
            self.z = None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._fh.close()
        return self.proc.returncode

    # ------------------------------------------------------------- requests
    def key(self, name: str, channel: str) -> str:
        return f"{PREFIX}/{name}/@{channel}"

    def request(self, name: str, channel: str, body: dict | None = None,
                params: str = "", timeout: float = 5.0) -> list[Reply]:
        assert self.z is not None
        sel = self.key(name, channel) + (f"?{params}" if params else "")
        return get(self.z, sel, pack(body) if body is not None else None, timeout)

    def create(self, name: str, kind: str, config: dict[str, Any]) -> None:
        replies = self.request(name, "create", {"v": 1, "kind": kind, "config": config})
        assert [r.code for r in replies] == ["ok"], (name, [r.payload[:300] for r in replies])

    def delete(self, name: str) -> None:
        self.request(name, "delete")

    def stats(self, name: str) -> dict[str, Any]:
        replies = self.request(name, "stats")
        assert [r.code for r in replies] == ["ok"], (name, [r.payload[:300] for r in replies])
        return replies[0].body()

    def put(self, name: str, payload: bytes) -> None:
        assert self.z is not None
        self.z.put(self.key(name, "samples"), payload,
                   congestion_control=zenoh.CongestionControl.BLOCK)

    def feed(self, name: str, rows: np.ndarray, pub: str = "feeder", seq: int = 0,
             batch: int = 100) -> int:
        for i in range(0, rows.shape[0], batch):
            self.put(name, samples_raw(rows[i:i + batch], pub=pub, seq=seq + i))
        end = seq + rows.shape[0]
        wait_for(lambda: self.stats(name)["stream"]["publishers"].get(pub, -1) >= end, 10.0,
                 f"{name}: rows up to {end}")
        return end

    def snapshot_record(self, name: str) -> bytes:
        """The session's snapshot record, re-encoded (a snapshot is written on request)."""
        assert self.z is not None and self.snapshot is not None
        replies = get(self.z, f"{PREFIX}/@daemon/{self.id}/snapshot", timeout=10.0)
        assert [r.code for r in replies] == ["ok"], [r.payload[:300] for r in replies]
        doc = read_snapshot(self.snapshot)
        recs = [r for r in doc["sessions"] if r["name"] == name]
        assert len(recs) == 1, name
        return pack(recs[0])


def simulate(kind: str, config: dict[str, Any], n: int, seed: int) -> np.ndarray:
    return np.ascontiguousarray(estimators.get(kind).simulate(config, n,
                                                              np.random.default_rng(seed)))


# ====================================================================== the shared daemon
@dataclass
class Hostile:
    d: Frischd
    control_before: tuple[bytes, bytes, bytes] = (b"", b"", b"")
    counter: list[int] = field(default_factory=lambda: [0])

    def fresh(self, what: str) -> str:
        self.counter[0] += 1
        return f"h/{what}/{self.counter[0]}"

    def control(self) -> tuple[bytes, bytes, bytes]:
        """@estimate reply, @stats reply and snapshot record of the control session."""
        est = self.d.request(CONTROL, "estimate")
        stats = self.d.request(CONTROL, "stats")
        assert [r.code for r in est] == ["ok"] and [r.code for r in stats] == ["ok"], \
            ([r.payload[:200] for r in est], [r.payload[:200] for r in stats])
        return est[0].payload, stats[0].payload, self.d.snapshot_record(CONTROL)


@contextlib.contextmanager
def guarded(h: Hostile, rss_limit: int = 0) -> Iterator[dict[str, Any]]:
    """Around one case: the daemon stays up, the control is byte-identical, RSS bounded
    (by ``RSS_GROWTH_LIMIT`` or ``rss_limit``)."""
    before = h.control()
    rss0 = rss_bytes(h.d.proc.pid)
    info: dict[str, Any] = {"max_reply": 0}
    yield info
    assert h.d.alive(), f"daemon down: {h.d.log_tail()}"
    after = h.control()
    assert after[0] == before[0], "control @estimate reply changed"
    assert after[1] == before[1], "control @stats reply changed"
    assert after[2] == before[2], "control snapshot record changed"
    grown = rss_bytes(h.d.proc.pid) - rss0
    assert grown < (rss_limit or RSS_GROWTH_LIMIT), f"RSS grew by {grown / 2**20:.1f} MiB"
    assert info["max_reply"] <= REPLY_LIMIT, f"a reply of {info['max_reply']} bytes"


def put_and_observe(h: Hostile, name: str, payloads: list[bytes], timeout: float = 10.0,
                    expect_messages: int | None = None) -> dict[str, int]:
    """Put payloads on ``name``; -> new error codes, plus ``accepted`` rows if any."""
    base = h.d.stats(name)["stream"]
    for p in payloads:
        h.d.put(name, p)
    want = expect_messages if expect_messages is not None else len(payloads)
    wait_for(lambda: h.d.stats(name)["stream"]["messages"] >= base["messages"] + want,
             timeout, f"{name}: {want} messages counted")
    time.sleep(0.05)
    st = h.d.stats(name)["stream"]
    out = {c: n - base["error_codes"].get(c, 0) for c, n in st["error_codes"].items()
           if n != base["error_codes"].get(c, 0)}
    if st["samples"] > base["samples"]:
        out["accepted"] = st["samples"] - base["samples"]
    return out


def all_replies_ok(h: Hostile, name: str, info: dict[str, Any]) -> None:
    """@stats, @estimate, @config and ?history of ``name`` reply (never internal), bounded."""
    for channel, params in (("stats", ""), ("estimate", ""), ("config", ""),
                            ("estimate", "history=100")):
        replies = h.d.request(name, channel, params=params, timeout=10.0)
        assert [r.code for r in replies] == ["ok"], \
            (channel, params, [r.payload[:300] for r in replies])
        info["max_reply"] = max(info["max_reply"], *(len(r.payload) for r in replies))


