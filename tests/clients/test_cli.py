"""The ``frisch`` CLI against a real daemon, as a user's script would drive it."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np

from frisch import estimators
from frisch.estimators.checks import assert_close
from tests.e2e_support import ROOT, DaemonProcess, connect_client


def frisch(proc, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "frisch.clients.cli", *args[:1],
           "--connect", proc.endpoint, *args[1:]]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    if check and out.returncode != 0:
        raise AssertionError(f"{cmd} -> {out.returncode}\n{out.stdout}\n{out.stderr}")
    return out


def test_create_feed_get_list_delete(daemon, tmp_path):
    proc, client = daemon
    out = frisch(proc, "create", "lab/rig-1", "--kind", "bbrf", "--set", "n=3", "--set", "m=20",
                 "--set", "noise_cov=[0.3,0.3,0.3]")
    assert json.loads(out.stdout)["noise_cov"] is not None
    rows = estimators.get("bbrf").simulate({"n": 3, "m": 20}, 1000, np.random.default_rng(5))
    csv = tmp_path / "rows.csv"
    lines = [",".join(repr(v) for v in r) for r in rows.tolist()]
    csv.write_text("x1,x2,x3\n" + "\n".join(lines) + "\n")
    out = frisch(proc, "feed", "lab/rig-1", "--csv", str(csv), "--batch", "64")
    assert "fed 1000 rows x 3 columns" in out.stdout
    # `feed` returned only once the daemon had every row
    assert client.stats("lab/rig-1")["lab/rig-1"]["stream"]["samples"] == 1000

    out = frisch(proc, "get", "lab/**", "--json")
    got = json.loads(out.stdout)
    assert [g["name"] for g in got] == ["lab/rig-1"]
    assert set(got[0]) == {"name", "kind", "estimate"}
    ref = estimators.create("bbrf", n=3, m=20, noise_cov=[0.3, 0.3, 0.3])
    ref.update(rows)
    est = got[0]["estimate"]
    assert_close(est["center"], ref.estimate()["center"])
    assert est["samples"] == 1000

    table = frisch(proc, "get", "lab/**").stdout
    assert "lab/rig-1" in table and "center=" in table

    frisch(proc, "create", "lab/rig-2", "--kind", "frisch", "--set", "n=3")
    listed = json.loads(frisch(proc, "list", "--json").stdout)
    assert [s["name"] for s in listed] == ["lab/rig-1", "lab/rig-2"]
    assert listed[1]["config"]["n"] == 3

    out = frisch(proc, "feed", "lab/rig-2", "--simulate", "bbrf-paper", "--samples", "500")
    assert "fed 500 rows" in out.stdout
    assert client.estimate("lab/rig-2")["samples"] == 500

    frisch(proc, "delete", "lab/rig-2")
    assert [g["name"] for g in json.loads(frisch(proc, "get", "**", "--json").stdout)] == \
        ["lab/rig-1"]


def test_cli_errors_exit_non_zero_with_the_code(daemon):
    proc, _ = daemon
    out = frisch(proc, "create", "a/b", "--kind", "bbrf", "--set", "n=3", "--set", "m=1",
                 check=False)
    assert out.returncode == 2 and "invalid_config" in out.stderr and "m" in out.stderr
    out = frisch(proc, "delete", "a/none", check=False)
    assert out.returncode == 2 and "unknown_session" in out.stderr


def test_watch_once_and_status(daemon):
    proc, client = daemon
    client.create("w/one", "frisch", n=3)
    client.feed("w/one", estimators.get("frisch").simulate({"n": 3}, 200,
                                                           np.random.default_rng(1)))
    out = frisch(proc, "watch", "w/**", "--once")
    assert "w/one" in out.stdout and "200" in out.stdout
    status = json.loads(frisch(proc, "status", "--json").stdout)
    assert status[0]["sessions"] == 1 and status[0]["counters"]["samples"] == 200


def test_make_run_demo_shows_live_estimates(tmp_path):
    """What `make run` starts: frischd --demo prints live estimates within seconds."""
    log = tmp_path / "log"
    d = DaemonProcess("--demo", log_path=log)
    c = connect_client(d.endpoint)
    try:
        d.wait_ready(c)
        deadline = time.monotonic() + 30
        printed = ""
        while time.monotonic() < deadline:
            printed = log.read_text()
            if any("demo/static/bbrf" in ln and "samples=" in ln for ln in printed.splitlines()):
                break
            time.sleep(0.2)
        got = c.get("demo/**")
    finally:
        c.close()
        assert d.stop() == 0
    assert "frisch demo: feeding" in printed
    table = [ln for ln in printed.splitlines() if "demo/static/bbrf" in ln and "samples=" in ln]
    assert table, printed[-2000:]
    assert got["demo/static/bbrf"]["estimate"]["samples"] > 0
    assert {"demo/static/bbrf", "demo/static/frisch"} <= set(got)
