"""The hostile-input suite (issue 14): a careless or hostile third party against frischd.

Everything here talks to a real ``frischd`` subprocess through its own raw
zenoh session and msgpack: no project client code. Every finding class of
issue 14 is one group of parametrized cases, one test id per input:

* ``seq``      — counters: ``seq`` past the wire's bound (2**53) refused ``bad_seq``,
  and no counter the daemon keeps can make a reply or a snapshot unencodable;
* ``rows``     — the smaller ones: 1 x 5 000 000 rows refused ``bad_shape`` before
  decoding, strings/booleans/nulls in rows refused, and the usual malformed puts;
* ``request``  — bad queries: ``?history=-1`` is ``bad_parameter``, ``exist_ok`` with an
  unknown kind is ``unknown_kind``, client mistakes are never ``internal``;
* ``extreme``  — one finite but extreme row (1e200) refused with a code by every kind,
  and the kind still answers (no ``internal``, finite estimate) after good rows;
* ``memory``   — publisher ids and the history ring are bounded: replies and RSS;
* ``replay``   — rejected zero-row messages must not evict a real publisher's position;
* ``slow``     — one legal but expensive session must not freeze the others;
* ``config``   — bad config files: exit status 2, the key named, no traceback;
* ``signals``  — a burst of SIGTERM/SIGINT: bounded stop, status 0, the stop snapshot;
* ``acl``      — the shipped ACL files give each role exactly its verbs;
* ``restore``  — a snapshot record named ``ctl/*`` never becomes a live session.

For each case on the shared daemon (one per module) the harness checks: the
code (a clear one, never ``internal``), the daemon still up, a control
session's ``@estimate`` reply, ``@stats`` reply and snapshot record
byte-identical before and after, and nothing unbounded (RSS growth, reply
sizes). Expected behaviour is the *fixed* behaviour issue 14 asks for.
"""

from __future__ import annotations

import contextlib
import math
import os
import secrets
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
import pytest
import zenoh

from frisch import estimators

ROOT = Path(__file__).resolve().parents[2]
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


@pytest.fixture(scope="module")
def hostile(tmp_path_factory) -> Iterator[Hostile]:
    tmp = tmp_path_factory.mktemp("hostile")
    d = Frischd(tmp, "--publish-interval", "0.05", "--history", "100",
                "--limit", f"max_state_bytes={STATE_LIMIT}").connect()
    try:
        d.create(CONTROL, CONTROL_KIND, CONTROL_CFG)
        d.feed(CONTROL, simulate(CONTROL_KIND, CONTROL_CFG, 300, 1), pub="ctl")
        h = Hostile(d)
        # the publisher caches the control's reply once published (a query before that
        # caches one with an earlier "time"): wait until it is stable over 6 intervals
        def stable() -> bool:
            first = h.control()[0]
            time.sleep(0.3)
            return h.control()[0] == first

        wait_for(stable, 10.0, "a stable control reply")
        yield h
    finally:
        d.stop()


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


# ====================================================================== seq (finding 2)
def _seq_cases() -> list[tuple[str, list[bytes], dict[str, int]]]:
    one = np.array([[0.25]])
    two = np.array([[0.25], [0.5]])
    return [
        ("seq-2**64-1-raw", [samples_raw(one, pub="x", seq=2**64 - 1)], {"bad_seq": 1}),
        ("seq-2**64-1-rows", [samples_rows([[0.25]], pub="x", seq=2**64 - 1)], {"bad_seq": 1}),
        ("seq-2**63-raw", [samples_raw(one, pub="x", seq=2**63)], {"bad_seq": 1}),
        ("seq-2**63-two-publishers", [samples_raw(one, pub="a", seq=2**63),
                                      samples_raw(one, pub="b", seq=2**63)], {"bad_seq": 2}),
        ("seq-2**53-raw", [samples_raw(one, pub="x", seq=MAX_SEQ)], {"bad_seq": 1}),
        ("seq-rows-cross-the-bound", [samples_raw(two, pub="x", seq=MAX_SEQ - 1)],
         {"bad_seq": 1}),
        ("seq-2**53-no-pub", [samples_rows([[0.25]], seq=MAX_SEQ)], {"bad_seq": 1}),
        ("seq-at-the-bound-accepted", [samples_raw(one, pub="x", seq=MAX_SEQ - 1)],
         {"accepted": 1}),
        ("seq-normal-then-2**64-1", [samples_raw(one, pub="x", seq=0),
                                     samples_raw(one, pub="x", seq=2**64 - 1)],
         {"accepted": 1, "bad_seq": 1}),
    ]


SEQ_CASES = _seq_cases()


@pytest.mark.parametrize("payloads,expected", [(p, e) for _, p, e in SEQ_CASES],
                         ids=[i for i, _, _ in SEQ_CASES])
def test_seq(hostile: Hostile, payloads: list[bytes], expected: dict[str, int]) -> None:
    name = hostile.fresh("seq")
    hostile.d.create(name, "noisy-ar", {"n": 2})
    try:
        with guarded(hostile) as info:
            got = put_and_observe(hostile, name, payloads)
            assert got == expected
            all_replies_ok(hostile, name, info)
            hostile.d.snapshot_record(name)         # every snapshot still works
    finally:
        hostile.d.delete(name)


def test_seq_many_fresh_publishers_cannot_overflow_counters(hostile: Hostile) -> None:
    """2100 publishers each starting just below the bound: ``missing`` adds up past 2**64."""
    name = hostile.fresh("seq-missing")
    hostile.d.create(name, "noisy-ar", {"n": 2})
    try:
        with guarded(hostile) as info:
            payloads = [samples_raw(np.array([[0.1 * (i % 7)]]), pub=f"p{i}", seq=MAX_SEQ - 1)
                        for i in range(2100)]
            got = put_and_observe(hostile, name, payloads, timeout=30.0)
            assert "internal" not in got
            all_replies_ok(hostile, name, info)
            hostile.d.snapshot_record(name)
    finally:
        hostile.d.delete(name)


# ====================================================================== rows (finding 8)
def _rows_cases() -> list[tuple[str, bytes, set[str]]]:
    one = np.array([[0.5]])
    return [
        ("rows-1x5000000", samples_rows([[0] * 5_000_000]), {"bad_shape"}),
        ("rows-200000x1", samples_rows([[0.5]] * 200_000), {"bad_shape", "too_many_rows"}),
        ("rows-strings", samples_rows([["1.5"]]), {"bad_shape", "bad_rows"}),
        ("rows-numeric-strings", samples_rows([["1"], ["2"], ["3"]]), {"bad_shape", "bad_rows"}),
        ("rows-booleans", samples_rows([[True], [False]]), {"bad_shape", "bad_rows"}),
        ("rows-bool-and-float", samples_rows([[True], [0.5]]), {"bad_shape", "bad_rows"}),
        ("rows-null", samples_rows([[None]]), {"bad_shape", "bad_rows"}),
        ("rows-map-value", samples_rows([[{"x": 1}]]), {"bad_shape", "bad_rows"}),
        ("rows-ragged", samples_rows([[1.0], [1.0, 2.0]]), {"bad_shape"}),
        ("rows-nan", samples_rows([[math.nan]]), {"non_finite"}),
        ("raw-inf", samples_raw(np.array([[math.inf]])), {"non_finite"}),
        ("raw-wrong-width", samples_raw(np.ones((3, 2))), {"bad_width"}),
        ("raw-huge-shape", pack({"v": 1, "shape": [10**12, 10**12], "data": b"\0" * 8}),
         {"too_many_rows"}),
        ("raw-shape-lies", pack({"v": 1, "shape": [4, 1], "data": b"\0" * 8}), {"bad_shape"}),
        ("raw-negative-shape", pack({"v": 1, "shape": [-1, 1], "data": b""}), {"bad_shape"}),
        ("garbage", b"\xc1\xff\x00garbage", {"bad_payload"}),
        ("empty-payload", b"", {"bad_payload"}),
        ("version-99", pack({"v": 99, "rows": [[1.0]]}), {"bad_version"}),
        ("pub-is-a-number", samples_raw(one, pub=5, seq=0), {"bad_payload"}),
        ("pub-1MiB-rows-form", samples_rows([[0.5]], pub="x" * 2**20, seq=0), {"bad_payload"}),
        ("pub-1MiB-raw-form", samples_raw(one, pub="y" * 2**20, seq=0), {"bad_payload"}),
        ("seq-float", samples_rows([[0.5]], pub="x", seq=1.5), {"bad_payload"}),
        ("empty-batch", samples_raw(np.ones((0, 1))), {"empty_batch"}),
    ]


ROWS_CASES = _rows_cases()


@pytest.mark.parametrize("payload,codes", [(p, c) for _, p, c in ROWS_CASES],
                         ids=[i for i, _, _ in ROWS_CASES])
def test_rows(hostile: Hostile, payload: bytes, codes: set[str]) -> None:
    name = hostile.fresh("rows")
    hostile.d.create(name, "noisy-ar", {"n": 2})
    try:
        with guarded(hostile) as info:
            t0 = time.monotonic()
            got = put_and_observe(hostile, name, [payload])
            took = time.monotonic() - t0
            assert len(got) == 1 and set(got) <= codes and list(got.values()) == [1], got
            assert took < 2.0, f"{took:.2f} s to refuse"
            all_replies_ok(hostile, name, info)
    finally:
        hostile.d.delete(name)


# ====================================================================== requests (finding 8)
def _request_cases() -> list[tuple[str, str, dict | None, str, str, bool]]:
    """(id, channel, body, parameters, expected code, on an existing session)"""
    k = "noisy-ar"
    return [
        ("history-negative", "estimate", None, "history=-1", "bad_parameter", True),
        ("history-not-a-number", "estimate", None, "history=lots", "bad_parameter", True),
        ("history-float", "estimate", None, "history=1.5", "bad_parameter", True),
        ("max-age-nan", "estimate", None, "max_age=nan", "bad_parameter", True),
        ("max-age-negative", "estimate", None, "max_age=-1", "bad_parameter", True),
        ("exist-ok-unknown-kind", "create", {"v": 1, "kind": "no-such-kind", "exist_ok": True},
         "", "unknown_kind", True),
        ("exist-ok-bad-config", "create",
         {"v": 1, "kind": k, "config": {"n": "two"}, "exist_ok": True}, "", "invalid_config",
         True),
        ("exist-ok-config-not-a-map", "create",
         {"v": 1, "kind": k, "config": [1], "exist_ok": True}, "", "invalid_config", True),
        ("exist-ok-other-config", "create",
         {"v": 1, "kind": k, "config": {"n": 3}, "exist_ok": True}, "", "exists", True),
        ("eiv-filter-sigma-yu-1e308", "create",
         {"v": 1, "kind": "eiv-filter", "config": {"alpha": [-0.5], "beta": [1.0, 0.5],
                                                  "sigma_u": 0.1, "sigma_y": 0.1,
                                                  "sigma_yu": 1e308}}, "", "invalid_config",
         False),
        ("eiv-filter-sigma-u-inf", "create",
         {"v": 1, "kind": "eiv-filter", "config": {"alpha": [-0.5], "beta": [1.0, 0.5],
                                                  "sigma_u": math.inf, "sigma_y": 0.1}}, "",
         "invalid_config", False),
        ("create-kind-missing", "create", {"v": 1}, "", "invalid_config", False),
        ("create-empty-payload", "create", None, "", "invalid_config", False),
        ("create-huge-order", "create", {"v": 1, "kind": k, "config": {"n": 10**9}}, "",
         "limit_exceeded", False),
        ("create-frisch-pair-n-32", "create", {"v": 1, "kind": "frisch-pair",
                                               "config": {"n": 32}}, "", "limit_exceeded",
         False),
        ("reset-unknown", "reset", None, "", "unknown_session", False),
        ("delete-unknown", "delete", None, "", "unknown_session", False),
    ]


REQUEST_CASES = _request_cases()


@pytest.mark.parametrize("channel,body,params,code,existing",
                         [c[1:] for c in REQUEST_CASES], ids=[c[0] for c in REQUEST_CASES])
def test_request(hostile: Hostile, channel: str, body: dict | None, params: str, code: str,
                 existing: bool) -> None:
    name = hostile.fresh("req")
    if existing:
        hostile.d.create(name, "noisy-ar", {"n": 2})
        hostile.d.feed(name, simulate("noisy-ar", {"n": 2}, 50, 3))
    try:
        with guarded(hostile) as info:
            replies = hostile.d.request(name, channel, body, params)
            info["max_reply"] = max([0, *(len(r.payload) for r in replies)])
            assert [r.code for r in replies] == [code], [r.payload[:300] for r in replies]
    finally:
        hostile.d.delete(name)


def test_request_bad_name(hostile: Hostile) -> None:
    assert hostile.d.z is not None
    with guarded(hostile):
        replies = get(hostile.d.z, f"{PREFIX}/h/bad~name/@create",
                      pack({"v": 1, "kind": "noisy-ar"}))
        assert [r.code for r in replies] == ["bad_name"]


# ====================================================================== extreme rows (4)
EXTREME_KINDS: dict[str, dict[str, Any]] = {
    "blind-fir": {"n": 2}, "frisch-pair": {"n": 3}, "noisy-ar": {"n": 2},
    "rls": {"na": 1, "nb": 1}, "rfs": {"na": 1, "nb": 1},
    "eiv-filter": {"alpha": [-0.5], "beta": [1.0, 0.5], "sigma_u": 0.1, "sigma_y": 0.1},
    "frisch": {"n": 3}, "bbrf": {"n": 3}, "rafs": {"na": 1, "nb": 1},
    "frisch-dynamic": {"na": 1, "nb": 1}, "frisch-coloured": {}, "rfs-coloured": {},
}
EXTREME_CASES = [(k, 1e200) for k in EXTREME_KINDS] + [("noisy-ar", -1e300), ("rls", 1e155),
                                                      ("blind-fir", 1e155)]


def _finite(obj: Any) -> bool:
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(_finite(v) for k, v in obj.items() if k != "stream")
    if isinstance(obj, list):
        return all(_finite(v) for v in obj)
    return True


@pytest.mark.parametrize("kind,value", EXTREME_CASES,
                         ids=[f"{k}-{v:g}" for k, v in EXTREME_CASES])
def test_extreme_finite_rows(hostile: Hostile, kind: str, value: float) -> None:
    config = EXTREME_KINDS[kind]
    name = hostile.fresh(f"extreme-{kind}")
    hostile.d.create(name, kind, config)
    good = simulate(kind, config, 600, 11)
    try:
        with guarded(hostile) as info:
            end = hostile.d.feed(name, good[:300])
            bad = good[:1].copy()
            bad[:, 1 if kind == "frisch-pair" else 0:] = value     # keep the group index
            got = put_and_observe(hostile, name, [samples_raw(bad, pub="feeder", seq=end)])
            assert set(got) <= {"degenerate", "bad_rows"} and len(got) == 1, got
            hostile.d.feed(name, good[300:], seq=end + 1)
            time.sleep(0.15)                                    # a publication pass or two
            all_replies_ok(hostile, name, info)
            body = hostile.d.request(name, "estimate")[0].body()
            est = body["estimate"]
            assert "non_finite" not in (est.get("flags") or []), est.get("flags")
            assert _finite(est), "an estimate with NaN/Inf after good rows"
            errors = hostile.d.stats(name)["stream"]["error_codes"]
            assert "internal" not in errors, errors
    finally:
        hostile.d.delete(name)


# ====================================================================== memory (finding 7)
def test_memory_publisher_ids_of_1MiB(hostile: Hostile) -> None:
    """64 publisher ids of 1 MiB each: refused, replies stay small, and nothing is kept.

    64 MiB of payload pass through zenoh's channel and the ingest worker, and the
    allocator keeps what it once held, so the first round may grow RSS by about the
    payload's size; the same round again must not grow it further (nothing is retained
    per publisher id).
    """
    name = hostile.fresh("mem-pub")
    hostile.d.create(name, "noisy-ar", {"n": 2})
    try:
        for round_, limit in ((0, 2 * 64 * 2**20), (1, 16 * 2**20)):
            with guarded(hostile, rss_limit=limit) as info:
                payloads = [samples_raw(np.array([[0.5]]),
                                        pub=f"{round_}{i:03d}" + "x" * 2**20, seq=0)
                            for i in range(64)]
                got = put_and_observe(hostile, name, payloads, timeout=30.0)
                assert set(got) <= {"bad_payload", "limit_exceeded"}, got
                all_replies_ok(hostile, name, info)
                assert info["max_reply"] < 256 * 1024, f"reply of {info['max_reply']} bytes"
    finally:
        hostile.d.delete(name)


def test_memory_history_ring_is_counted(hostile: Hostile) -> None:
    """A wide ``frisch`` session publishes big estimates into its 100-deep history ring:
    the ring's bytes count against ``max_state_bytes`` (2 MB here)."""
    name = hostile.fresh("mem-history")
    n = 128
    try:
        with guarded(hostile) as info:
            replies = hostile.d.request(name, "create", {"v": 1, "kind": "frisch",
                                                         "config": {"n": n}})
            if replies and replies[0].code == "limit_exceeded":
                return                                   # refused up front: bounded too
            assert [r.code for r in replies] == ["ok"], [r.payload[:300] for r in replies]
            rows = simulate("frisch", {"n": n}, 2000, 5)
            seq = 0
            t_end = time.monotonic() + 4.0
            while time.monotonic() < t_end:                 # a new estimate every pass
                chunk = rows[seq % 1900:seq % 1900 + 20]
                hostile.d.put(name, samples_raw(chunk, pub="w", seq=seq))
                seq += chunk.shape[0]
                time.sleep(0.02)
            hist = hostile.d.request(name, "estimate", params="history=100", timeout=10.0)
            assert [r.code for r in hist] == ["ok"]
            size = len(hist[0].payload)
            assert size <= 1.25 * STATE_LIMIT, \
                f"?history=100 reply of {size / 1e6:.1f} MB > max_state_bytes (2 MB)"
            info["max_reply"] = size
    finally:
        hostile.d.delete(name)


# ====================================================================== replay (finding 8)
def test_replay_after_64_rejected_zero_row_messages(hostile: Hostile) -> None:
    """64 zero-row messages with fresh pub ids must not evict a real publisher's
    position: its replay is then counted as duplicates, not applied twice."""
    name = hostile.fresh("replay")
    hostile.d.create(name, "noisy-ar", {"n": 2})
    rows = simulate("noisy-ar", {"n": 2}, 100, 9)
    try:
        with guarded(hostile):
            hostile.d.feed(name, rows, pub="real")
            applied = hostile.d.stats(name)["samples"]
            got = put_and_observe(hostile, name, [samples_raw(np.ones((0, 1)), pub=f"z{i}",
                                                              seq=0) for i in range(64)])
            assert got == {"empty_batch": 64}, got
            put_and_observe(hostile, name, [samples_raw(rows, pub="real", seq=0)])
            st = hostile.d.stats(name)
            assert st["samples"] == applied, "the replay was applied twice"
            assert st["stream"]["publishers"].get("real") == 100
    finally:
        hostile.d.delete(name)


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


# ====================================================================== ACLs (finding 6)
@dataclass
class AclSetup:
    d: Frischd
    users: dict[str, str]

    def session(self, user: str) -> zenoh.Session:
        return open_session(self.d.endpoint, {"transport/auth/usrpwd/user": user,
                                              "transport/auth/usrpwd/password": self.users[user]})


@pytest.fixture(scope="module")
def acl(tmp_path_factory) -> Iterator[AclSetup]:
    tmp = tmp_path_factory.mktemp("acl")
    users = {u: secrets.token_urlsafe(12) for u in ("admin", "sensor", "reader")}
    (tmp / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in users.items()))
    (tmp / "users.txt").chmod(0o600)
    text = (SECURITY / "acl-usrpwd.json5").read_text().replace("/etc/frisch/", f"{tmp}/")
    conf = tmp / "acl.json5"
    conf.write_text(text)
    d = Frischd(tmp, "--zenoh-config", str(conf), "--publish-interval", "0.05",
                zconf={"transport/auth/usrpwd/user": "admin",
                       "transport/auth/usrpwd/password": users["admin"]}).connect()
    try:
        d.create("site/a", "noisy-ar", {"n": 2})
        d.feed("site/a", simulate("noisy-ar", {"n": 2}, 100, 8))
        yield AclSetup(d, users)
    finally:
        d.stop()


def _collect(z: zenoh.Session, key: str) -> tuple[Any, list[str]]:
    seen: list[str] = []
    sub = z.declare_subscriber(key, lambda s: seen.append(str(s.key_expr)))
    return sub, seen


def test_acl_reader_cannot_forge_an_estimate(acl: AclSetup) -> None:
    admin = acl.d.z
    assert admin is not None
    sub, seen = _collect(admin, f"{PREFIX}/**/@estimate")
    time.sleep(0.3)
    try:
        with acl.session("reader") as reader:
            time.sleep(0.3)
            for _ in range(5):
                reader.put(f"{PREFIX}/site/forged/@estimate", pack({"v": 1, "forged": True}))
            time.sleep(0.5)
    finally:
        sub.undeclare()
    assert f"{PREFIX}/site/forged/@estimate" not in seen


def test_acl_reader_cannot_declare_a_daemon_token(acl: AclSetup) -> None:
    admin = acl.d.z
    assert admin is not None
    with acl.session("reader") as reader:
        token = reader.liveliness().declare_token(f"{PREFIX}/@daemon/fake/alive")
        time.sleep(0.5)
        alive = [str(r.ok.key_expr) for r in admin.liveliness().get(
            f"{PREFIX}/@daemon/*/alive", timeout=2.0) if r.ok is not None]
        token.undeclare()
    assert f"{PREFIX}/@daemon/fake/alive" not in alive
    assert f"{PREFIX}/@daemon/{acl.d.id}/alive" in alive


def test_acl_sensor_cannot_subscribe_to_samples(acl: AclSetup) -> None:
    with acl.session("sensor") as sensor:
        sub, seen = _collect(sensor, f"{PREFIX}/**/@samples")
        time.sleep(0.5)
        acl.d.feed("site/a", simulate("noisy-ar", {"n": 2}, 20, 9), pub="adm",
                   seq=10_000 + int(time.time() * 1000) % 100_000)
        time.sleep(0.3)
        sub.undeclare()
    assert seen == []


def test_acl_sensor_cannot_put_stats(acl: AclSetup) -> None:
    admin = acl.d.z
    assert admin is not None
    sub, seen = _collect(admin, f"{PREFIX}/**/@stats")
    time.sleep(0.3)
    try:
        with acl.session("sensor") as sensor:
            time.sleep(0.3)
            for _ in range(5):
                sensor.put(f"{PREFIX}/site/a/@stats", pack({"v": 1, "samples": 10**9}))
            time.sleep(0.5)
    finally:
        sub.undeclare()
    assert seen == []


def test_acl_roles_keep_their_verbs(acl: AclSetup) -> None:
    """The fix takes nothing a role needs: a sensor feeds and reads its acknowledgements,
    a reader queries and watches estimates, sees the status and the daemon's token."""
    with acl.session("sensor") as sensor, acl.session("reader") as reader:
        before = acl.d.stats("site/a")["samples"]
        sensor.put(f"{PREFIX}/site/a/@samples",
                   samples_raw(simulate("noisy-ar", {"n": 2}, 10, 10), pub="sens", seq=0))
        wait_for(lambda: acl.d.stats("site/a")["samples"] == before + 10, 5.0, "sensor rows")
        ack = get(sensor, f"{PREFIX}/site/a/@stats")
        assert [r.code for r in ack] == ["ok"]
        assert get(sensor, f"{PREFIX}/site/a/@estimate", timeout=1.0) == []
        got = get(reader, f"{PREFIX}/site/**/@estimate")
        assert [r.code for r in got] == ["ok"]
        assert [r.code for r in get(reader, acl.d.status_key)] == ["ok"]
        alive = [r for r in reader.liveliness().get(f"{PREFIX}/@daemon/**/alive", timeout=2.0)
                 if r.ok is not None]
        assert len(alive) == 1
        sub, seen = _collect(reader, f"{PREFIX}/**/@estimate")
        time.sleep(0.3)
        acl.d.feed("site/a", simulate("noisy-ar", {"n": 2}, 10, 12), pub="adm2")
        wait_for(lambda: seen, 5.0, "a publication seen by the reader")
        sub.undeclare()
        assert get(reader, f"{PREFIX}/site/a/@reset", timeout=1.0) == []
        reader.put(f"{PREFIX}/site/a/@samples", samples_raw(np.ones((5, 1)), pub="rd", seq=0))
        time.sleep(0.3)
        assert "rd" not in acl.d.stats("site/a")["stream"]["publishers"]


# --------------------------------------------------------------- the same for mutual TLS
def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def _make_pki(d: Path, names: list[str]) -> None:
    """A CA and, per name, a PKCS#8 key and a certificate with that CN (test only)."""
    _openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", "ca.ec.pem", cwd=d)
    _openssl("pkcs8", "-topk8", "-nocrypt", "-in", "ca.ec.pem", "-out", "ca.key.pem", cwd=d)
    _openssl("req", "-x509", "-new", "-key", "ca.key.pem", "-sha256", "-days", "1",
             "-subj", "/CN=ca", "-out", "ca.pem", cwd=d)
    (d / "server.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n"
                                  "extendedKeyUsage=serverAuth\n")
    (d / "client.ext").write_text("extendedKeyUsage=clientAuth\n")
    for name in names:
        _openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out",
                 f"{name}.ec.pem", cwd=d)
        _openssl("pkcs8", "-topk8", "-nocrypt", "-in", f"{name}.ec.pem", "-out",
                 f"{name}.key.pem", cwd=d)
        _openssl("req", "-new", "-key", f"{name}.key.pem", "-subj", f"/CN={name}", "-out",
                 f"{name}.csr", cwd=d)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key.pem",
                 "-CAcreateserial", "-days", "1", "-sha256", "-extfile",
                 "server.ext" if name == "server" else "client.ext", "-out", f"{name}.pem",
                 cwd=d)


def test_acl_mtls_reader_cannot_forge_nor_declare(tmp_path) -> None:
    tls = tmp_path / "tls"
    tls.mkdir()
    _make_pki(tls, ["server", "admin", "reader"])
    text = (SECURITY / "mtls-acl.json5").read_text().replace("/etc/frisch/", f"{tmp_path}/")
    conf = tmp_path / "mtls.json5"
    conf.write_text(text)
    ep = f"tls/127.0.0.1:{free_port()}"

    def cert(who: str) -> dict[str, Any]:
        return {"transport/link/tls/root_ca_certificate": str(tls / "ca.pem"),
                "transport/link/tls/enable_mtls": True,
                "transport/link/tls/connect_certificate": str(tls / f"{who}.pem"),
                "transport/link/tls/connect_private_key": str(tls / f"{who}.key.pem")}

    d = Frischd(tmp_path, "--zenoh-config", str(conf), "--publish-interval", "0.05",
                listen=ep, zconf=cert("admin")).connect()
    try:
        assert d.z is not None
        d.create("lab/a", "noisy-ar", {"n": 2})
        sub, seen = _collect(d.z, f"{PREFIX}/**/@estimate")
        with open_session(ep, cert("reader")) as reader:
            time.sleep(0.3)
            token = reader.liveliness().declare_token(f"{PREFIX}/@daemon/fake/alive")
            for _ in range(5):
                reader.put(f"{PREFIX}/lab/forged/@estimate", pack({"v": 1, "forged": True}))
            got = get(reader, f"{PREFIX}/lab/**/@estimate")
            time.sleep(0.5)
            alive = [str(r.ok.key_expr) for r in d.z.liveliness().get(
                f"{PREFIX}/@daemon/*/alive", timeout=2.0) if r.ok is not None]
            token.undeclare()
        sub.undeclare()
        assert [r.code for r in got] == ["ok"]               # the reader still reads
        assert f"{PREFIX}/lab/forged/@estimate" not in seen
        assert f"{PREFIX}/@daemon/fake/alive" not in alive
        assert f"{PREFIX}/@daemon/{d.id}/alive" in alive
    finally:
        d.stop()
