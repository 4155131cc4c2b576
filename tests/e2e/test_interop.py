"""Issue 13 acceptance: third-party zenoh clients feed, query and watch a live frischd.

The ``zenoh`` command of the zenoh-cli package (a test dependency) and plain
zenoh-python sessions with no project code do the work; the numbers are
checked against the same rows fed through the project's own Client.
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import textwrap
import threading
import time
import uuid
from collections import Counter
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from frisch import estimators
from frisch.estimators.checks import assert_close
from tests.e2e_support import running_daemon

pytestmark = pytest.mark.e2e

ZENOH_CLI = Path(sys.executable).parent / "zenoh"
CONFIG = {"n": 3, "m": 20}


def _rows(n: int, seed: int) -> np.ndarray:
    return estimators.get("bbrf").simulate(CONFIG, n, np.random.default_rng(seed))


def _csv(rows: np.ndarray) -> str:
    return "\n".join(",".join(repr(float(v)) for v in r) for r in rows)


def _cli(ep: str, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    cmd = [str(ZENOH_CLI), "--connect", ep, "--mode", "client",
           "--cfg", "scouting/multicast/enabled:false", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _cli_json(ep: str, selector: str) -> list[dict]:
    out = _cli(ep, "get", "-s", selector, "--decoder", "json")
    assert out.returncode == 0, out.stderr
    return [json.loads(line) for line in out.stdout.splitlines() if line.strip()]


def _plain_session(ep: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([ep]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def _wait(client, name: str, n: int, counter: str = "samples", timeout: float = 20.0) -> dict:
    """The session's stats once ``stream[counter]`` reached ``n`` (bounded wait)."""
    deadline = time.monotonic() + timeout
    while True:
        stats = client.stats(name).get(name)
        st = stats["stream"] if stats else {}
        if st and st[counter] >= n:
            return stats
        if time.monotonic() > deadline:
            raise AssertionError(f"{name}: {st} after {timeout}s, {n} rows expected")
        time.sleep(0.05)


def _core(est: dict) -> dict:
    return {k: v for k, v in est.items() if k != "stream"}


@pytest.fixture
def live(tmp_path):
    with running_daemon("--publish-interval", "0.05", tmp_path=tmp_path) as (proc, client):
        yield proc, client


def test_zenoh_cli_creates_by_selector_feeds_csv_and_reads_json(live):
    proc, client = live
    ep = proc.endpoint
    rows = _rows(300, 1)
    created = _cli_json(ep, "frisch/cli/x/@create?kind=bbrf;n=3;m=20;format=json")
    assert created[0]["created"] is True and created[0]["config"]["m"] == 20
    for part in np.array_split(rows, 3):                   # CSV text, 100 rows a message
        out = _cli(ep, "put", "-k", "frisch/cli/x/@samples", f"--value={_csv(part)}")
        assert out.returncode == 0, out.stderr
    _wait(client, "cli/x", 300)
    client.create("cli/ref", "bbrf", **CONFIG)
    client.feed("cli/ref", rows)                            # the project's own client
    got = _cli_json(ep, "frisch/cli/**/@estimate?format=json")
    by_name = {b["name"]: b for b in got}
    assert set(by_name) == {"cli/x", "cli/ref"}
    assert by_name["cli/x"]["estimate"]["stream"]["samples"] == 300
    assert_close(_core(by_name["cli/x"]["estimate"]), _core(client.estimate("cli/ref")))
    stats = _cli_json(ep, "frisch/cli/x/@stats?format=json")
    assert stats[0]["stream"]["errors"] == 0
    status = _cli_json(ep, f"frisch/@daemon/{proc.id}/status?format=json")
    assert status[0]["id"] == proc.id
    # an error as JSON: zenoh-cli logs the error payload; it is readable text
    out = _cli(ep, "get", "-s", "frisch/cli/nobody/@reset?format=json", "--decoder", "json")
    assert '"code":"unknown_session"' in out.stderr


def test_zenoh_cli_subscribes_to_json_publications(live):
    proc, client = live
    ep = proc.endpoint
    client.create("sub/x", "bbrf", **CONFIG)
    key = "frisch/sub/x/@estimate/json"
    cmd = [str(ZENOH_CLI), "--connect", ep, "--mode", "client",
           "--cfg", "scouting/multicast/enabled:false",
           "subscribe", "-k", key, "--decoder", "json"]
    sub = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    lines: queue.Queue[str] = queue.Queue()

    def read() -> None:
        assert sub.stdout is not None
        for line in sub.stdout:
            lines.put(line)

    threading.Thread(target=read, daemon=True).start()
    probe = client.z.declare_publisher(key)       # matches once the CLI's subscriber is up
    try:
        deadline = time.monotonic() + 20
        while not probe.matching_status.matching:
            assert time.monotonic() < deadline, "the zenoh CLI never subscribed"
            time.sleep(0.05)
        rows = _rows(200, 2)
        client.feed("sub/x", rows)
        last = None
        while time.monotonic() < deadline + 10:
            try:
                body = json.loads(lines.get(timeout=0.5))
            except queue.Empty:
                continue
            last = body
            if body["estimate"]["samples"] == 200:
                break
        assert last is not None and last["estimate"]["samples"] == 200
        assert_close(_core(last["estimate"]), _core(client.estimate("sub/x")))
    finally:
        probe.undeclare()
        sub.kill()
        sub.wait(timeout=5)


def test_a_plain_zenoh_session_reads_replies_by_their_encoding(live):
    proc, client = live
    client.create("plain/x", "bbrf", **CONFIG)
    client.feed("plain/x", _rows(100, 3))
    with _plain_session(proc.endpoint) as z:
        replies = list(z.get("frisch/plain/**/@estimate", timeout=5.0))
        assert len(replies) == 1 and replies[0].ok is not None
        sample = replies[0].ok
        assert str(sample.encoding) == "application/msgpack;frisch/v1"
        body = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        assert body["estimate"]["samples"] == 100
        # z_get.py's way: payload.to_string() on a JSON reply
        replies = list(z.get("frisch/plain/x/@estimate?format=json", timeout=5.0))
        assert str(replies[0].ok.encoding) == "application/json"
        assert json.loads(replies[0].ok.payload.to_string())["name"] == "plain/x"
        err = list(z.get("frisch/plain/nobody/@reset?format=json", timeout=5.0))[0].err
        assert str(err.encoding) == "application/json"
        assert json.loads(err.payload.to_string())["code"] == "unknown_session"
        err = list(z.get("frisch/plain/nobody/@reset", timeout=5.0))[0].err
        assert str(err.encoding) == "application/msgpack;frisch/v1"


SENSOR = textwrap.dedent("""
    import json, sys, time
    import zenoh
    ep, key, path = sys.argv[1:4]
    rows = json.load(open(path))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([ep]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as z:
        pub = z.declare_publisher(key, encoding=zenoh.Encoding("application/json"),
                                  congestion_control=zenoh.CongestionControl.BLOCK)
        for row in rows:
            pub.put(json.dumps(row))
        time.sleep(1.0)              # closing a session drops what is still in flight
""")


def test_a_source_session_fed_by_a_sensor_process_equals_samples(live, tmp_path):
    proc, client = live
    key = f"sensors/{uuid.uuid4().hex[:8]}/flow"
    client.request("frisch/src/x/@create", {"v": 1, "kind": "bbrf",
                                            "config": {**CONFIG, "source": key,
                                                       "source_format": "json"}})
    assert client.config("src/x")["src/x"]["config"]["source"] == key
    rows = _rows(240, 4)
    path = tmp_path / "rows.json"
    path.write_text(json.dumps(rows.tolist()))
    time.sleep(0.3)
    out = subprocess.run([sys.executable, "-c", SENSOR, proc.endpoint, key, str(path)],
                         capture_output=True, text=True, timeout=60,
                         env={**os.environ, "PYTHONPATH": ""})
    assert out.returncode == 0, out.stderr
    stats = _wait(client, "src/x", 240)
    assert stats["stream"]["samples"] == 240 and stats["stream"]["messages"] == 240
    client.create("src/ref", "bbrf", **CONFIG)
    client.feed("src/ref", rows)
    assert_close(_core(client.estimate("src/x")), _core(client.estimate("src/ref")))


BAD_INPUTS = [
    (b"1,2,3\n4,5", "bad_shape"),                 # ragged rows
    (b"1.5,abc,2", "bad_shape"),                  # text in a number field
    (b"1,2,3\n\n4,5,6", "bad_shape"),             # an empty line
    (b"1,NaN,3", "non_finite"),                   # NaN written as text
    (b"1,-Infinity,3", "non_finite"),
    (b"1,1e999,3", "non_finite"),                 # a huge number
    (b"\xef\xbb\xbf1,2,3", "bad_payload"),        # a byte-order mark
    (b"1,2", "bad_width"),                        # wrong width
    (b"1,2,3,4", "bad_width"),
    (b"[1, NaN, 3]", "non_finite"),
    (b"[1, 1e400, 3]", "non_finite"),
    (b"[[1,2,3],[4,5]]", "bad_shape"),
    (b'[[1,"x",3]]', "bad_shape"),
    (b"[[1,false,3]]", "bad_shape"),
    (b"[[1,2,3]", "bad_payload"),                 # broken JSON
    (b'{"rows": "1,2,3"}', "bad_shape"),
    (b"[]", "empty_batch"),
    (b'{"v": 9, "rows": [[1,2,3]]}', "bad_version"),
    (b'{"rows": [[1,2,3]], "pub": 5, "seq": 0}', "bad_payload"),
    (b"[[1,2,3]]" + b" " * 20 + b"x", "bad_payload"),
]


def test_bad_json_and_csv_inputs_get_their_codes_and_a_control_stays_identical(live):
    proc, client = live
    client.create("bad/x", "bbrf", **CONFIG)
    client.create("bad/control", "bbrf", **CONFIG)
    client.feed("bad/x", _rows(60, 5))
    client.feed("bad/control", _rows(60, 6))
    time.sleep(0.3)                                # the publisher built the control's reply
    with _plain_session(proc.endpoint) as z:
        def snapshot() -> tuple[bytes, bytes, bytes]:
            est = list(z.get("frisch/bad/control/@estimate", timeout=5.0))[0].ok
            stats = list(z.get("frisch/bad/control/@stats", timeout=5.0))[0].ok
            state = list(z.get("frisch/bad/x/@estimate", timeout=5.0))[0].ok
            body = msgpack.unpackb(state.payload.to_bytes(), raw=False)["estimate"]
            return (est.payload.to_bytes(), stats.payload.to_bytes(),
                    json.dumps(_core(body), sort_keys=True).encode())
        before = snapshot()
        pub = z.declare_publisher("frisch/bad/x/@samples",
                                  congestion_control=zenoh.CongestionControl.BLOCK)
        for payload, _ in BAD_INPUTS:
            pub.put(payload)
        _wait(client, "bad/x", 1 + len(BAD_INPUTS), "messages")
        after = snapshot()
    assert after[0] == before[0] and after[1] == before[1]        # control: byte-identical
    assert after[2] == before[2]                                   # bad/x: estimate unchanged
    st = client.stats("bad/x")["bad/x"]["stream"]
    assert st["samples"] == 60
    assert st["error_codes"] == dict(Counter(code for _, code in BAD_INPUTS))
    status = client.status()[0]
    for code, count in Counter(code for _, code in BAD_INPUTS).items():
        assert status["error_codes"].get(code, 0) >= count


def test_a_source_created_by_selector_survives_a_restart(tmp_path):
    snap = tmp_path / "frischd.snapshot"
    key = f"sensors/{uuid.uuid4().hex[:8]}/flow"
    with running_daemon("--snapshot", str(snap), tmp_path=tmp_path) as (proc, client):
        created = _cli_json(proc.endpoint, f"frisch/rs/x/@create?kind=bbrf;n=3;m=20;"
                                           f"source={key};source_format=csv;format=json")
        assert created[0]["config"]["source"] == key
    rows = _rows(50, 7)
    with running_daemon("--snapshot", str(snap), tmp_path=tmp_path) as (proc, client):
        cfg = client.config("rs/x")["rs/x"]["config"]
        assert (cfg["source"], cfg["source_format"]) == (key, "csv")
        out = _cli(proc.endpoint, "put", "-k", key, f"--value={_csv(rows)}")
        assert out.returncode == 0, out.stderr
        stats = _wait(client, "rs/x", 50)
        assert stats["stream"]["messages"] == 1 and stats["stream"]["errors"] == 0
        client.create("rs/ref", "bbrf", **CONFIG)
        client.feed("rs/ref", rows)
        assert_close(_core(client.estimate("rs/x")), _core(client.estimate("rs/ref")))


def test_publications_survive_a_delete_and_a_recreate_of_the_same_name(live):
    """Each session publishes through a declared zenoh publisher, kept by name: a session
    deleted and created again under its name publishes its new stream, with its encoding."""
    proc, client = live
    got: queue.Queue = queue.Queue()
    with _plain_session(proc.endpoint) as z:
        sub = z.declare_subscriber(
            "frisch/pubs/*/@estimate",
            lambda s: got.put((str(s.encoding), msgpack.unpackb(s.payload.to_bytes()))))
        time.sleep(0.3)                         # the subscription reaches the daemon

        def samples_seen(n: int) -> int:
            deadline = time.monotonic() + 10
            last = -1
            while time.monotonic() < deadline and last != n:
                try:
                    encoding, body = got.get(timeout=0.5)
                except queue.Empty:
                    continue
                assert encoding == "application/msgpack;frisch/v1"
                last = body["estimate"]["samples"]
            return last

        client.create("pubs/x", "bbrf", **CONFIG)
        client.feed("pubs/x", _rows(100, 4))
        assert samples_seen(100) == 100
        client.delete("pubs/x")
        client.create("pubs/x", "bbrf", **CONFIG)
        client.feed("pubs/x", _rows(40, 5))
        assert samples_seen(40) == 40             # the new stream, not the old one's 100
        sub.undeclare()
