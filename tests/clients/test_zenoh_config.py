"""``frisch.clients.zenoh_config``: the one zenoh configuration every client opens."""

from __future__ import annotations

import json
from pathlib import Path

from frisch.clients import DEFAULT_ENDPOINT, zenoh_config
from frisch.clients.cli import build_parser


def get(conf, key: str):
    return json.loads(conf.get_json(key))


def test_client_defaults() -> None:
    conf = zenoh_config()
    assert get(conf, "mode") == "client"
    assert get(conf, "connect/endpoints") == [DEFAULT_ENDPOINT]
    assert get(conf, "scouting/multicast/enabled") is False


def test_one_or_several_connect_endpoints() -> None:
    assert get(zenoh_config("tcp/127.0.0.1:9"), "connect/endpoints") == ["tcp/127.0.0.1:9"]
    several = ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"]
    assert get(zenoh_config(several), "connect/endpoints") == several
    assert get(zenoh_config(tuple(several)), "connect/endpoints") == several


def test_peer_listens_only_where_told() -> None:
    peer = zenoh_config("tcp/127.0.0.1:9", mode="peer")
    assert get(peer, "mode") == "peer" and get(peer, "listen/endpoints") == []
    sink = zenoh_config(mode="peer", listen=["tcp/127.0.0.1:9"])
    assert get(sink, "listen/endpoints") == ["tcp/127.0.0.1:9"]
    assert get(sink, "connect/endpoints") == []          # a listening node connects nowhere
    assert get(sink, "scouting/multicast/enabled") is False


def test_config_file_then_our_keys_then_extra(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text('{\n  // a user\'s file\n  mode: "peer",\n'
                    '  connect: { endpoints: ["tcp/10.9.9.9:7447"] },\n'
                    '  transport: { auth: { usrpwd: { user: "ops", password: "pw" } } },\n}\n')
    conf = zenoh_config("tcp/127.0.0.1:9", config_file=str(path),
                        extra={"transport/link/tx/lease": 5000, "mode": "client"})
    assert get(conf, "mode") == "client"
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:9"]
    assert get(conf, "transport/auth/usrpwd/user") == "ops"
    assert get(conf, "transport/link/tx/lease") == 5000


def test_every_command_is_registered() -> None:
    """Commands are registered explicitly: none can drop out silently."""
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert list(sub.choices) == ["create", "delete", "reset", "list", "config", "get", "feed",
                                 "watch", "status", "kinds", "bench", "demo", "loadgen", "plot"]
