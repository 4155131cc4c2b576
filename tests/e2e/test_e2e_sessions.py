"""End to end over real zenoh on 127.0.0.1: a real frischd subprocess and client sessions.

Three sessions in two subtrees; wildcard gets return exactly the matching
subtree; a monitor receives updates; a second client queries while the first
feeds; every bad input gets its error and leaves the state as it was; the
daemon shuts down cleanly.
"""

from __future__ import annotations

import signal
import threading
import time

import msgpack
import numpy as np
import pytest

from frisch import estimators, wire
from frisch.clients.client import FrischError
from frisch.estimators.checks import assert_close
from tests.e2e_support import DaemonProcess, connect_client

PAPER_NOISE = [0.3, 0.3, 0.3 * (1.5**2 + 1.2**2)]     # delta * var(x_i), BBRF paper §IV
SESSIONS = {
    "plant-a/line-1": ("bbrf", {"n": 3, "m": 20, "noise_cov": PAPER_NOISE}),
    "plant-a/line-2": ("frisch", {"n": 3}),
    "plant-b/line-1": ("bbrf", {"n": 3, "m": 20}),
}


def _rows(n: int, seed: int, noisy: bool = False) -> np.ndarray:
    """Rows of the BBRF paper's model: exact (the paper adds the noise analytically to
    every window covariance) or with real Gaussian noise of variance 0.3 var(x_i)."""
    cfg = {"n": 3, "m": 20} if noisy else {"n": 3, "m": 20, "noise_cov": PAPER_NOISE}
    return estimators.get("bbrf").simulate(cfg, n, np.random.default_rng(seed))


def _without_stream(est: dict) -> dict:
    return {k: v for k, v in est.items() if k != "stream"}


@pytest.fixture
def three(daemon):
    proc, client = daemon
    for name, (kind, cfg) in SESSIONS.items():
        client.create(name, kind, **cfg)
    return proc, client


def test_wildcard_get_returns_exactly_the_subtree(three):
    _, c = three
    assert set(c.get("plant-a/**")) == {"plant-a/line-1", "plant-a/line-2"}
    assert set(c.get("plant-b/*")) == {"plant-b/line-1"}
    assert set(c.get("*/line-1")) == {"plant-a/line-1", "plant-b/line-1"}
    assert set(c.get("**")) == set(SESSIONS)
    assert c.get("plant-c/**") == {}
    assert set(c.list()) == set(SESSIONS)
    for name, (kind, _) in SESSIONS.items():
        assert c.config(name)[name]["kind"] == kind


def test_estimates_equal_an_in_process_reference(three):
    _, c = three
    data = {name: _rows(2000, 1, noisy=name.startswith("plant-b")) for name in SESSIONS}
    for name in SESSIONS:
        assert c.feed(name, data[name], batch=137) == 2000
    got = c.get("**")
    for name, (kind, cfg) in SESSIONS.items():
        ref = estimators.create(kind, **cfg)
        ref.update(data[name])
        est = got[name]["estimate"]
        assert_close(_without_stream(est), ref.estimate(), name)
        assert est["stream"]["samples"] == 2000
        assert est["stream"]["missing"] == 0 and est["stream"]["duplicates"] == 0
    # bbrf with the paper's analytic noise: the box contains the truth
    e = got["plant-a/line-1"]["estimate"]
    assert e["windows"] == 100 and e["windows_rejected"] == 0 and not e["empty"]
    assert all(lo <= t <= hi for lo, t, hi in zip(e["lower"], (1.5, 1.2), e["upper"], strict=True))


def test_max_age_over_the_network(three):
    _, c = three
    name = "plant-a/line-1"
    assert c.feed(name, _rows(400, 2), batch=100) == 400
    exact = c.get(name)[name]
    assert exact["estimate"]["samples"] == 400
    # a recent cached reply is acceptable: same samples, no newer than the exact one
    recent = c.get("plant-a/**", max_age=60.0)
    assert set(recent) == {"plant-a/line-1", "plant-a/line-2"}
    assert recent[name]["estimate"]["samples"] == 400
    assert recent[name]["time"] <= time.time()
    with pytest.raises(FrischError) as err:
        c.get("plant-a/**", max_age=-1.0)
    assert err.value.code == "bad_parameter"
    assert c.stats(name)[name]["samples"] == 400          # the session is as it was


def test_monitor_receives_updates(three):
    proc, c = three
    received: list[dict] = []
    lock = threading.Lock()

    def on_update(body):
        with lock:
            received.append(body)

    monitor = connect_client(proc.endpoint)
    try:
        sub = monitor.watch("plant-a/**", on_update)
        time.sleep(0.3)                       # let the subscription propagate
        for i in range(10):
            c.feed("plant-a/line-1", _rows(200, 10 + i), batch=200)
            c.feed("plant-a/line-2", _rows(50, 30 + i), batch=50)
            time.sleep(0.06)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            with lock:
                last = {b["name"]: b["estimate"]["samples"] for b in received}
            if last.get("plant-a/line-1") == 2000 and last.get("plant-a/line-2") == 500:
                break
            time.sleep(0.05)
        sub.undeclare()
    finally:
        monitor.close()
    names = {b["name"] for b in received}
    assert names == {"plant-a/line-1", "plant-a/line-2"}     # nothing from plant-b
    assert last == {"plant-a/line-1": 2000, "plant-a/line-2": 500}
    per = [b["estimate"]["samples"] for b in received if b["name"] == "plant-a/line-1"]
    assert per == sorted(per) and len(per) >= 3                # monotone, several updates


def test_second_client_queries_while_first_feeds(three):
    proc, c = three
    other = connect_client(proc.endpoint)
    seen: list[int] = []
    errors: list[Exception] = []

    def feeder():
        try:
            for i in range(40):
                c.feed("plant-b/line-1", _rows(100, 100 + i, noisy=True), batch=100,
                       wait=False)
                time.sleep(0.005)
            c.wait_for("plant-b/line-1", 4000)
        except Exception as exc:   # surfaced by the assertion below
            errors.append(exc)

    t = threading.Thread(target=feeder)
    try:
        t.start()
        while t.is_alive() and len(seen) < 500:
            est = other.estimate("plant-b/line-1")
            seen.append(est["samples"])
        t.join(timeout=30)
        final = other.estimate("plant-b/line-1")
    finally:
        other.close()
    assert not errors
    assert len(seen) >= 5
    assert seen == sorted(seen)                      # never goes backwards
    assert all(s % 100 == 0 for s in seen)           # a consistent copy: whole batches only
    assert final["samples"] == 4000


def test_bad_puts_are_counted_and_change_nothing(three):
    proc, c = three
    name = "plant-a/line-1"
    c.feed(name, _rows(400, 2))
    before = c.estimate(name)
    key = wire.channel_key("frisch", name, "samples")
    ok_rows = _rows(5, 3)
    bad = {
        "bad_payload": [b"\xc1\xff garbage", msgpack.packb([1, 2, 3]),
                        msgpack.packb({"v": 1, "shape": [2, 3]})],
        "bad_version": [msgpack.packb({"v": 99, "rows": [[1, 2, 3]]})],
        "bad_shape": [msgpack.packb({"v": 1, "shape": [2, 3], "data": b"\x00" * 7}),
                      msgpack.packb({"v": 1, "rows": [[1, 2], [3]]})],
        "bad_width": [wire.encode_samples(np.ones((4, 5)))],
        "non_finite": [wire.encode_samples(np.vstack([ok_rows, [np.nan, 1, 1]])),
                       wire.encode_samples(np.vstack([ok_rows, [np.inf, 1, 1]]))],
        "empty_batch": [wire.encode_samples(np.zeros((0, 3)))],
    }
    for payloads in bad.values():
        for p in payloads:
            c.z.put(key, p)
    c.z.put(wire.channel_key("frisch", "plant-zz/nobody", "samples"), wire.encode_samples(ok_rows))
    expected = sum(len(v) for v in bad.values())
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        stream = c.stats(name)[name]["stream"]
        if stream["errors"] >= expected:
            break
        time.sleep(0.05)
    assert stream["errors"] == expected
    assert stream["error_codes"] == {code: len(v) for code, v in bad.items()}
    after = c.estimate(name)
    assert _without_stream(after) == _without_stream(before)
    # the put for the unknown session went last, on another key: it may be applied in
    # the worker's next pass, after the session's own errors were counted
    deadline = time.monotonic() + 5
    status = c.status()[0]
    while "unknown_session" not in status["error_codes"] and time.monotonic() < deadline:
        time.sleep(0.05)
        status = c.status()[0]
    assert status["error_codes"]["unknown_session"] == 1
    for code, v in bad.items():
        assert status["error_codes"][code] == len(v)
    # and the session still works
    c.feed(name, _rows(20, 4))
    assert c.estimate(name)["samples"] == 420


@pytest.mark.parametrize("name,kind,config,code", [
    ("plant-a/line-1", "bbrf", {"n": 3, "m": 20}, "exists"),
    ("new/one", "no-such-kind", {}, "unknown_kind"),
    ("new/one", "bbrf", {"n": 3, "m": 2}, "invalid_config"),
    ("new/one", "bbrf", {"n": 1, "m": 20}, "invalid_config"),
    ("new/one", "frisch", {"n": 3, "typo": 1}, "invalid_config"),
    ("new/one", "bbrf", {"n": 10_000, "m": 20}, "limit_exceeded"),
])
def test_bad_requests_get_error_replies(three, name, kind, config, code):
    _, c = three
    def snapshot():
        return {n: _without_stream(b["estimate"]) for n, b in c.get("**").items()}

    before = snapshot()
    with pytest.raises(FrischError) as info:
        c.create(name, kind, **config)
    assert info.value.code == code
    assert info.value.message
    assert snapshot() == before
    assert "new/one" not in c.list()


def test_unknown_session_lifecycle_errors(three):
    _, c = three
    for op in (c.delete, c.reset):
        with pytest.raises(FrischError) as info:
            op("plant-a/nope")
        assert info.value.code == "unknown_session"
    with pytest.raises(FrischError) as info:
        c.request(wire.channel_key("frisch", "plant-a/line-1", "create"), None)
    assert info.value.code == "invalid_config"           # no kind given
    with pytest.raises(FrischError) as info:
        c.request(wire.channel_key("frisch", "plant-a/x", "create"), {"kind": 3})
    assert info.value.code == "invalid_config"


def test_reset_and_delete(three):
    _, c = three
    c.feed("plant-a/line-2", _rows(300, 5))
    c.reset("plant-a/line-2")
    est = c.estimate("plant-a/line-2")
    assert est["samples"] == 0 and est["ready"] is False
    assert est["stream"]["resets"] == 1
    c.feed("plant-a/line-2", _rows(10, 6))                # the same publisher keeps feeding
    assert c.estimate("plant-a/line-2")["samples"] == 10
    c.delete("plant-a/line-2")
    assert set(c.get("plant-a/**")) == {"plant-a/line-1"}
    c.create("plant-a/line-2", "frisch", n=3)              # the name can be reused
    assert c.estimate("plant-a/line-2")["samples"] == 0


def test_duplicates_and_gaps_are_counted(three):
    _, c = three
    name = "plant-b/line-1"
    key = wire.channel_key("frisch", name, "samples")
    rows = _rows(60, 7, noisy=True)
    for seq in (0, 20, 20, 50):               # 20..39 twice; 40..49 missing
        c.z.put(key, wire.encode_samples(rows[seq:seq + 10 if seq == 50 else seq + 20],
                                         pub="p1", seq=seq))
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        st = c.stats(name)[name]["stream"]
        if st["publishers"].get("p1") == 60:
            break
        time.sleep(0.02)
    assert st["duplicates"] == 20 and st["missing"] == 10 and st["samples"] == 50
    ref = estimators.create("bbrf", n=3, m=20)
    ref.update(np.vstack([rows[0:40], rows[50:60]]))
    assert_close(_without_stream(c.estimate(name)), ref.estimate())


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_daemon_shuts_down_cleanly(tmp_path, sig):
    d = DaemonProcess(log_path=tmp_path / "log")
    c = connect_client(d.endpoint)
    try:
        d.wait_ready(c)
        c.create("x/y", "frisch", n=3)
        c.feed("x/y", _rows(100, 8))
        watcher = c.watch("x/**", lambda body: None)
        t0 = time.monotonic()
        rc = d.stop(sig, timeout=10)
        assert rc == 0
        assert time.monotonic() - t0 < 10
        watcher.undeclare()
    finally:
        c.close()
        if d.proc.poll() is None:
            d.kill()
    log = (tmp_path / "log").read_text()
    assert "event=daemon_stopped" in log


def test_bundle_over_the_network(three):
    """One reply per daemon over real zenoh, with the same estimates as one per session."""
    _, c = three
    assert c.feed("plant-a/line-2", _rows(200, 3), batch=50) == 200
    per = c.get("plant-a/**")
    one = c.get("plant-a/**", bundle=True)
    assert set(one) == set(per) == {"plant-a/line-1", "plant-a/line-2"}
    for name in per:
        assert one[name]["estimate"] == per[name]["estimate"]
    raw = c.request("frisch/plant-a/**/@estimate", parameters="bundle")
    assert len(raw) == 1 and raw[0]["count"] == 2
    with pytest.raises(FrischError) as err:
        c.get("plant-a/**", bundle=True, history=3)
    assert err.value.code == "bad_parameter"
