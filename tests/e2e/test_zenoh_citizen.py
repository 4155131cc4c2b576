"""A good zenoh citizen (issue 13): a default port that is not zenohd's, versions,
zenoh's own logs, JSON5 ``--zenoh`` values, ``ZENOH_CONFIG``, several ``--connect``."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

import frisch
from frisch.clients import DEFAULT_ENDPOINT, zenoh_config
from frisch.clients.cli import build_parser as cli_parser
from frisch.service import DaemonConfig
from frisch.service.config import ConfigError, parse_zenoh_item
from frisch.service.main import build_parser, config_from_args
from frisch.service.main import main as frischd_main
from tests.e2e_support import ROOT, DaemonProcess, connect_client, free_port

DEFAULT = "tcp/127.0.0.1:7450"


def run(*cmd: str, env: dict | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    import os

    return subprocess.run([sys.executable, "-m", *cmd], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


def get(conf, key: str):
    return json.loads(conf.get_json(key))


# ------------------------------------------------------------------- the port
def test_default_port_is_not_zenohds_and_everything_agrees() -> None:
    assert DaemonConfig().listen == [DEFAULT] and DEFAULT_ENDPOINT == DEFAULT
    assert cli_parser().parse_args(["status"]).connect == DEFAULT
    assert cli_parser().parse_args(["loadgen"]).connect == DEFAULT
    for doc in ("README.md", "docs/operations.md", "docs/cli.md"):
        text = (ROOT / doc).read_text()
        assert "127.0.0.1:7447" not in text, doc
        assert "7450" in text, doc
    assert "frischd --demo" in (ROOT / "Makefile").read_text()   # make run: the default port
    compose = (ROOT / "docker/compose.yaml").read_text()
    assert "tcp/router:7447" in compose                            # the router keeps zenohd's


# ---------------------------------------------------------------- versions
def test_versions() -> None:
    for cmd in (("frisch.service.main", "--version"), ("frisch.clients.cli", "--version")):
        out = run(*cmd)
        assert out.returncode == 0
        assert re.fullmatch(rf"frisch(d)? {re.escape(frisch.__version__)} \(wire \d+, zenoh "
                            r"[0-9.]+\)\n", out.stdout), out.stdout


def test_status_carries_version_and_zenoh_id() -> None:
    d = DaemonProcess()
    try:
        with connect_client(d.endpoint) as c:
            st = d.wait_ready(c)
            assert st["version"] == frisch.__version__
            assert re.fullmatch(r"[0-9a-f]{16,32}", st["zenoh_id"])
            assert st["zenoh_version"].startswith("1.")
    finally:
        d.stop()


# ---------------------------------------------------------------- zenoh's logs
def test_rust_log_switches_on_zenohs_logs(tmp_path) -> None:
    log = tmp_path / "d.log"
    d = DaemonProcess(log_path=log, env={"RUST_LOG": "info"})
    try:
        with connect_client(d.endpoint) as c:
            d.wait_ready(c)
    finally:
        d.stop()
    text = log.read_text()
    assert re.search(r"INFO.*zenoh::", re.sub(r"\x1b\[[0-9;]*m", "", text)), text[:2000]
    # without RUST_LOG: only errors from zenoh, our own logfmt lines as before
    quiet = tmp_path / "q.log"
    d = DaemonProcess(log_path=quiet, env={"RUST_LOG": ""})
    try:
        with connect_client(d.endpoint) as c:
            d.wait_ready(c)
    finally:
        d.stop()
    assert "zenoh::" not in quiet.read_text()
    assert "event=daemon_started" in quiet.read_text()


def test_frisch_cli_honours_rust_log() -> None:
    out = run("frisch.clients.cli", "status", "--connect", f"tcp/127.0.0.1:{free_port()}",
              "--timeout", "0.5", env={"RUST_LOG": "debug"}, timeout=60)
    assert "zenoh" in re.sub(r"\x1b\[[0-9;]*m", "", out.stderr)


# --------------------------------------------------------------- --zenoh JSON5
def test_zenoh_values_are_json5_parsed_by_zenoh() -> None:
    args = build_parser().parse_args([
        "--zenoh", "transport/link/tx/lease=5000",
        "--zenoh", "scouting/gossip={enabled: false, /* JSON5 */ multihop: false,}",
        "--zenoh", "transport/auth/usrpwd/user='ops'",
        "--zenoh", "transport/auth/usrpwd/password=plain-word"])
    cfg = config_from_args(args)
    cfg.validate()
    conf = cfg.zenoh_config()
    assert get(conf, "transport/link/tx/lease") == 5000
    assert get(conf, "scouting/gossip/enabled") is False
    assert get(conf, "scouting/gossip/multihop") is False
    assert get(conf, "transport/auth/usrpwd/user") == "ops"
    assert get(conf, "transport/auth/usrpwd/password") == "plain-word"


@pytest.mark.parametrize("item, fragment", [
    ("transport/link/tx/lease={oops", "transport/link/tx/lease"),
    ("no/such/key=1", "no/such/key"),
    ("transport/link/tx/lease=[1,2]", "transport/link/tx/lease"),
    ("novalue", "KEY=VALUE"),
])
def test_bad_zenoh_values_exit_2_naming_the_key(item, fragment, capsys) -> None:
    with pytest.raises(ConfigError, match=re.escape(fragment)):
        parse_zenoh_item(item)
    assert frischd_main(["--no-listen", "--zenoh", item]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err


def test_zenoh_values_in_the_config_file_are_checked(tmp_path) -> None:
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"zenoh": {"transport/link/tx/lease": "soon"}}))
    cfg = DaemonConfig.load(str(path))
    with pytest.raises(ConfigError, match="zenoh.transport/link/tx/lease"):
        cfg.validate()


# --------------------------------------------------------------- ZENOH_CONFIG
def test_zenoh_config_environment_variable(tmp_path, monkeypatch) -> None:
    path = tmp_path / "z.json5"
    path.write_text("{ transport: { link: { tx: { lease: 4321 } } }, // a comment\n}")
    monkeypatch.setenv("ZENOH_CONFIG", str(path))
    # the daemon
    cfg = DaemonConfig(id="zc", listen=[])
    cfg.validate()
    assert get(cfg.zenoh_config(), "transport/link/tx/lease") == 4321
    # the clients
    assert get(zenoh_config("tcp/127.0.0.1:9"), "transport/link/tx/lease") == 4321
    # --zenoh-config wins over the variable
    other = tmp_path / "o.json5"
    other.write_text("{ transport: { link: { tx: { lease: 1111 } } } }")
    cfg = DaemonConfig(id="zc", listen=[], zenoh_config_file=str(other))
    assert get(cfg.zenoh_config(), "transport/link/tx/lease") == 1111
    assert get(zenoh_config(config_file=str(other)), "transport/link/tx/lease") == 1111


def test_zenoh_config_variable_reaches_a_real_daemon(tmp_path: Path) -> None:
    port = free_port()
    path = tmp_path / "z.json5"
    path.write_text(json.dumps({"listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]}}))
    d = DaemonProcess("--no-listen", listen=False, env={"ZENOH_CONFIG": str(path)})
    d.port = port
    try:
        with connect_client(d.endpoint) as c:
            assert d.wait_ready(c)["id"] == d.id
    finally:
        d.stop()


# ------------------------------------------------------------ several --connect
def test_several_connect_endpoints() -> None:
    p = cli_parser()
    assert p.parse_args(["get", "x", "--connect", "tcp/a:1", "--connect", "tcp/b:2"]
                        ).connect == ["tcp/a:1", "tcp/b:2"]
    d = DaemonProcess()
    try:
        with connect_client(d.endpoint) as c:
            d.wait_ready(c)
        dead = f"tcp/127.0.0.1:{free_port()}"
        out = run("frisch.clients.cli", "status", "--json", "--connect", dead,
                  "--connect", d.endpoint)
        assert out.returncode == 0, out.stderr
        assert [s["id"] for s in json.loads(out.stdout)] == [d.id]
    finally:
        d.stop()
