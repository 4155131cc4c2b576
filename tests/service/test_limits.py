"""Limits: every one is a clear error code, never an out-of-memory.

Registry limits are checked on a ``Registry`` object directly (no zenoh needed);
the wire limits (rows per message, payload size, publication rate) through an
in-process daemon on a loopback port and a real client.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator

import msgpack
import numpy as np
import pytest
import zenoh

from frisch import estimators, wire
from frisch.clients.client import FrischError
from frisch.service import Daemon, DaemonConfig, DaemonError, Limits, Registry
from frisch.service.main import build_parser, config_from_args
from tests.e2e_support import connect_client, endpoint, free_port

KIND = "noisy-ar"


def make_registry(**limits: float) -> Registry:
    return Registry("frisch", ["**"], Limits(**limits))


@contextlib.contextmanager
def live_daemon(**kw) -> Iterator[tuple[Daemon, object]]:
    ep = endpoint(free_port())
    d = Daemon(DaemonConfig(id=f"limits-{ep[-5:]}", listen=[ep], **kw)).start()
    client = None
    try:
        client = connect_client(ep)
        yield d, client
    finally:
        if client is not None:
            client.close()
        d.stop()


def code_of(fn, *args, **kw) -> str:
    with pytest.raises(DaemonError) as info:
        fn(*args, **kw)
    return info.value.code


# ------------------------------------------------------------------ config
def test_limits_from_flags_and_json(tmp_path) -> None:
    path = tmp_path / "frischd.json"
    path.write_text(json.dumps({"limits": {"max_sessions": 7, "max_width": 9},
                                "snapshot": "s.bin", "snapshot_interval": 2.5,
                                "metrics": "127.0.0.1:9464"}))
    args = build_parser().parse_args(["--config", str(path), "--limit", "max_sessions=3",
                                      "--limit", "max_publish_rate=2.5"])
    cfg = config_from_args(args)
    cfg.validate()
    assert cfg.limits.max_sessions == 3            # flag beats file
    assert cfg.limits.max_width == 9               # file beats default
    assert cfg.limits.max_publish_rate == 2.5
    assert (cfg.snapshot, cfg.snapshot_interval, cfg.metrics) == ("s.bin", 2.5, "127.0.0.1:9464")
    with pytest.raises(ValueError, match="known limit"):
        config_from_args(build_parser().parse_args(["--limit", "max_bogus=1"]))
    with pytest.raises(ValueError, match="not a number"):
        config_from_args(build_parser().parse_args(["--limit", "max_sessions=lots"]))
    with pytest.raises(ValueError, match="unknown limits"):
        DaemonConfig.from_dict({"limits": {"max_everything": 1}})
    for bad in ({"max_sessions": 0}, {"max_payload_bytes": -1}, {"max_width": True}):
        with pytest.raises(ValueError, match="positive"):
            DaemonConfig(limits=Limits(**bad)).validate()
    with pytest.raises(ValueError, match="HOST:PORT"):
        DaemonConfig(metrics="9464").validate()
    with pytest.raises(ValueError, match="owns"):
        DaemonConfig(owns=["/abs/**"]).validate()


def test_zenoh_drops_giant_messages_before_python() -> None:
    conf = DaemonConfig(limits=Limits(max_payload_bytes=1000)).zenoh_config()
    assert json.loads(conf.get_json("transport/link/rx/max_message_size")) == 1000 + 65536


# ---------------------------------------------------------------- registry
def test_registry_limits_are_errors_and_leave_nothing_behind() -> None:
    d = make_registry(max_sessions=3, max_order=8, max_width=16, max_window=1000,
                    max_config_int=5000, max_window_cells=2000)
    for i in range(3):
        d.add(f"s/{i}", KIND, {"n": 2})
    assert code_of(d.add, "s/3", KIND, {"n": 2}) == "limit_exceeded"
    d.remove("s/0")
    d.add("s/3", KIND, {"n": 2})                  # room again after a delete
    d.remove("s/3")
    cases = [
        ({"n": 2, "q": 9}, "q=9 exceeds max_order"),
        ({"na": 9}, "na=9 exceeds max_order"),
        ({"n": 17}, "n=17 exceeds max_width"),
        ({"m": 1001}, "m=1001 exceeds max_window"),
        ({"n": 3, "m": 1000}, "m*n=3000 exceeds max_window_cells"),
        ({"weights": [1, 2, 10**12]}, "config.weights[2]=1000000000000 exceeds max_config_int"),
        ({"nested": {"deep": 10**7}}, "config.nested.deep=10000000 exceeds max_config_int"),
        ({"n": float("inf")}, "n=inf exceeds max_width"),
    ]
    for config, message in cases:
        with pytest.raises(DaemonError) as info:
            d.add("s/x", KIND, config)
        assert info.value.code == "limit_exceeded"
        assert message in info.value.message
    deep: dict = {}
    cur = deep
    for _ in range(12):
        cur["a"] = {}
        cur = cur["a"]
    assert code_of(d.add, "s/x", KIND, {"nested": deep}) == "invalid_config"
    assert code_of(d.add, "s/x", KIND, "not a map") == "invalid_config"
    assert code_of(d.add, "s/x", KIND, {"n": -1}) == "invalid_config"
    assert code_of(d.add, "s/x", "no-such-kind", {}) == "unknown_kind"
    assert code_of(d.add, "bad name", KIND, {}) == "bad_name"
    assert sorted(d.names()) == ["s/1", "s/2"]
    assert d.counters["creates"] - d.counters["deletes"] == 2


def test_state_size_limits() -> None:
    size = estimators.create(KIND, n=2).state_nbytes()   # the kind's arrays
    assert size > 100
    d = make_registry(max_state_bytes=size - 1)
    with pytest.raises(DaemonError, match="max_state_bytes") as info:
        d.add("big", KIND, {"n": 2})
    assert info.value.code == "limit_exceeded"
    d = make_registry(max_total_state_bytes=2 * size + size // 2)
    d.add("a", KIND, {"n": 2})
    d.add("b", KIND, {"n": 2})
    assert d.state_bytes == 2 * size
    with pytest.raises(DaemonError, match="max_total_state_bytes"):
        d.add("c", KIND, {"n": 2})
    d.remove("a")
    assert d.state_bytes == size
    d.add("c", KIND, {"n": 2})
    assert sorted(d.names()) == ["b", "c"]


# -------------------------------------------------------------------- wire
def wait_errors(d: Daemon, base: dict[str, int], total: int,
                timeout: float = 10.0) -> dict[str, int]:
    """Error codes counted since ``base``, once there are ``total`` of them."""
    def delta() -> dict[str, int]:
        codes = d.registry.error_codes
        return {k: v - base.get(k, 0) for k, v in codes.items() if v != base.get(k, 0)}

    deadline = time.monotonic() + timeout
    while sum(delta().values()) < total and time.monotonic() < deadline:
        time.sleep(0.01)
    return delta()


def test_wire_limits_rows_payload_and_publication_rate() -> None:
    lim = Limits(max_rows_per_message=50, max_payload_bytes=4096, max_publish_rate=5.0,
                 max_sessions=2)
    with live_daemon(limits=lim, publish_interval=0.01) as (d, c):
        c.create("w/a", KIND, n=2)
        c.create("w/b", KIND, n=2)
        with pytest.raises(FrischError) as info:
            c.create("w/c", KIND, n=2)
        assert info.value.code == "limit_exceeded"
        rows = estimators.get(KIND).simulate({"n": 2}, 400, np.random.default_rng(3))
        c.feed("w/a", rows[:40], batch=40)                       # under the limit: fine
        pub = c.z.declare_publisher(wire.channel_key("frisch", "w/a", "samples"),
                                    congestion_control=zenoh.CongestionControl.BLOCK)
        base = dict(d.registry.error_codes)
        pub.put(wire.encode_samples(rows[:51], pub="p", seq=0))   # 51 rows > 50
        codes = wait_errors(d, base, 1)
        assert codes == {"too_many_rows": 1}
        big = msgpack.packb({"v": 1, "pub": "p", "seq": 0, "rows": rows[:10].tolist(),
                             "pad": b"x" * 4096})
        assert 4096 < len(big) < 4096 + 65536
        pub.put(big)
        codes = wait_errors(d, base, 2)
        assert codes == {"too_many_rows": 1, "too_large": 1}
        # far beyond the limit: zenoh drops it on a TCP link (rx max_message_size), but
        # between local processes shared memory may deliver it; either way it is
        # refused, counted, and the stream goes on
        pub.put(b"\x00" * (4096 + 65536 + 10_000))
        pub.put(wire.encode_samples(rows[:51], pub="p", seq=0))
        deadline = time.monotonic() + 10
        while d.registry.error_codes.get("too_many_rows", 0) - base.get("too_many_rows", 0) < 2:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        codes = wait_errors(d, base, 3)
        assert codes["too_many_rows"] == 2 and codes["too_large"] in (1, 2)
        assert set(codes) == {"too_many_rows", "too_large"}
        stats = c.stats("w/a")["w/a"]
        assert stats["samples"] == 40
        assert stats["stream"]["error_codes"] == codes
        # publication rate: one-sided bound (a slow machine only publishes less)
        seen: list[float] = []
        sub = c.z.declare_subscriber(wire.channel_key("frisch", "w/b", "estimate"),
                                     lambda s: seen.append(time.monotonic()))
        t0 = time.monotonic()
        for i in range(10):
            c.feed("w/b", rows[i * 30:(i + 1) * 30], batch=30)
            time.sleep(0.03)
        time.sleep(0.25)
        elapsed = time.monotonic() - t0
        sub.undeclare()
        assert 1 <= len(seen) <= elapsed * lim.max_publish_rate + 1
        pub.undeclare()


def test_history_parameter_is_bounded() -> None:
    with live_daemon(history=3, publish_interval=0.01) as (_d, c):
        c.create("h/a", KIND, n=2)
        rows = estimators.get(KIND).simulate({"n": 2}, 200, np.random.default_rng(4))
        for i in range(6):
            c.feed("h/a", rows[i * 30:(i + 1) * 30], batch=30)
            time.sleep(0.03)
        got = c.get("h/a", history=10**9)["h/a"]
        assert 1 <= len(got["history"]) <= 3
        with pytest.raises(FrischError) as info:
            c.request(wire.channel_key("frisch", "h/a", "estimate"), parameters="history=x")
        assert info.value.code == "bad_parameter"
