"""docker/: the compose file parses and its commands are valid frischd/frisch command lines.

There is no Docker engine on the test machines, so this checks what can be
checked without one: the compose file's structure (with a small parser for the
YAML subset it is written in), that every daemon and load-generator command
parses with the real argument parsers and validates, that the shards' key
expressions are disjoint, and that the Dockerfile copies every package the
project installs. tests/e2e/test_shard.py runs the shard commands themselves.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from typing import Any

import zenoh

from frisch.clients.cli import build_parser as frisch_parser
from frisch.service.main import build_parser as frischd_parser
from frisch.service.main import config_from_args
from tests.e2e_support import ROOT

DOCKER = ROOT / "docker"


# ------------------------------------------------------------ tiny YAML subset
def _scalar(text: str) -> Any:
    text = text.strip()
    if not text:
        return None
    if text[0] in "[{\"":
        return json.loads(text)
    if re.fullmatch(r"-?\d+", text):
        return int(text)
    return text


def parse_yaml(text: str) -> Any:
    """Block mappings, block lists and JSON-style flow values; comments dropped."""
    lines = []
    for raw in text.splitlines():
        stripped = raw.split(" #")[0].rstrip() if not raw.lstrip().startswith("#") else ""
        if stripped.strip():
            lines.append((len(stripped) - len(stripped.lstrip()), stripped.strip()))

    def block(i: int, indent: int) -> tuple[Any, int]:
        if lines[i][1].startswith("- "):
            items = []
            while i < len(lines) and lines[i][0] == indent and lines[i][1].startswith("- "):
                items.append(_scalar(lines[i][1][2:]))
                i += 1
            return items, i
        out: dict[str, Any] = {}
        while i < len(lines) and lines[i][0] == indent:
            key, sep, rest = lines[i][1].partition(":")
            assert sep, f"not a mapping line: {lines[i][1]!r}"
            i += 1
            if rest.strip():
                out[key] = _scalar(rest)
            elif i < len(lines) and lines[i][0] > indent:
                out[key], i = block(i, lines[i][0])
            else:
                out[key] = None
        return out, i

    doc, end = block(0, lines[0][0])
    assert end == len(lines), f"unparsed line {lines[end]}"
    return doc


def compose() -> dict[str, Any]:
    return parse_yaml((DOCKER / "compose.yaml").read_text())


def daemon_config(command: list[str]):
    cfg = config_from_args(frischd_parser().parse_args(command))
    snap = cfg.snapshot
    if snap.startswith("/data/"):
        # /data is the image's volume: it exists in the container, not on this machine
        cfg.snapshot = os.path.join(tempfile.gettempdir(), os.path.basename(snap))
    cfg.validate()
    cfg.snapshot = snap
    return cfg


# ------------------------------------------------------------------- tests
def test_compose_services_and_daemon_commands() -> None:
    doc = compose()
    services = doc["services"]
    assert set(services) >= {"router", "shard-a", "shard-b", "loadgen"}
    assert services["router"]["image"].startswith("eclipse/zenoh:1.10")
    router_cmd = services["router"]["command"]
    listen = router_cmd[router_cmd.index("--listen") + 1]
    router_port = listen.rsplit(":", 1)[1]
    shards = {}
    for name in ("shard-a", "shard-b"):
        svc = services[name]
        assert svc["image"] == "frisch:latest"
        cfg = daemon_config(svc["command"])
        assert cfg.id == name and cfg.mode == "client" and cfg.listen == []
        assert cfg.connect == [f"tcp/router:{router_port}"]
        assert cfg.snapshot.startswith("/data/") and cfg.snapshot_interval > 0
        assert cfg.metrics.endswith(":9464")
        assert any(v.endswith(":/data") for v in svc["volumes"])
        assert svc["stop_signal"] == "SIGTERM"          # the final snapshot is written on it
        shards[name] = cfg
    assert services["shard-a"]["build"]["dockerfile"] == "docker/Dockerfile"
    a = [zenoh.KeyExpr(f"frisch/{o}") for o in shards["shard-a"].owns]
    b = [zenoh.KeyExpr(f"frisch/{o}") for o in shards["shard-b"].owns]
    assert not any(x.intersects(y) for x in a for y in b), "shards must own disjoint names"
    assert set(doc["volumes"]) == {"shard-a-data", "shard-b-data"}


def test_compose_loadgen_and_cli_commands_parse() -> None:
    services = compose()["services"]
    for name in ("loadgen", "cli"):
        svc = services[name]
        assert svc["entrypoint"] == ["frisch"]
        args = frisch_parser().parse_args(svc["command"])
        assert args.connect == "tcp/router:7447"
    lg = frisch_parser().parse_args(services["loadgen"]["command"])
    assert lg.command == "loadgen" and lg.name_prefix.startswith("plant-a/")
    assert lg.kind == "bbrf" and lg.sessions > 0 and lg.duration > 0


def test_dockerfile_installs_the_project_and_runs_frischd() -> None:
    text = (DOCKER / "Dockerfile").read_text()
    joined = re.sub(r"\\\n\s*", " ", text)
    entry = re.search(r"^ENTRYPOINT (\[.*\])$", joined, re.M)
    cmd = re.search(r"^CMD (\[.*\])$", joined, re.M)
    assert entry and json.loads(entry.group(1)) == ["frischd"]
    cfg = daemon_config(json.loads(cmd.group(1)))
    assert cfg.mode == "client" and cfg.snapshot.startswith("/data/")
    pyproject = (DOCKER.parent / "pyproject.toml").read_text()
    mapping = re.search(r"\[tool\.setuptools\.package-dir\]\n(.*?)(?:\n\n|\Z)", pyproject, re.S)
    ignore = (DOCKER / "Dockerfile.dockerignore").read_text()
    folders = {v.split("/")[0] for v in re.findall(r'= "([\w/]+)"', mapping.group(1))}
    assert {"src", "wire", "estimators", "service", "clients"} <= folders
    for pkg in sorted(folders):
        assert re.search(rf"^COPY {pkg} \./{pkg}$", text, re.M), f"Dockerfile misses {pkg}/"
        assert f"!{pkg}/**" in ignore, f"dockerignore excludes {pkg}/"
        assert (DOCKER.parent / pkg).is_dir()
    for needed in ("pyproject.toml", "README.md"):
        assert needed in text and f"!{needed}" in ignore
    assert "USER frisch" in text and "VOLUME /data" in text
    hc = re.search(r"HEALTHCHECK .*CMD (\[.*\])", joined)
    assert hc and "9464/metrics" in " ".join(json.loads(hc.group(1)))
