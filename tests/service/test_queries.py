"""The queryables (service/queries.py) without a network, and the daemon's start/stop order."""

from __future__ import annotations

import numpy as np
import pytest

from frisch import estimators, wire
from frisch.service import Daemon, DaemonConfig, Queries, Registry
from frisch.service.snapshot import read_snapshot
from tests.e2e_support import endpoint, free_port

KIND = "noisy-ar"


class _Payload:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Query:
    """What a handler sees of a ``zenoh.Query``."""

    def __init__(self, key: str, body: dict | bytes | None = None) -> None:
        self.key_expr = key
        self.parameters: dict[str, str] = {}
        raw = wire.encode(body) if isinstance(body, dict) else body
        self.payload = None if raw is None else _Payload(raw)
        self.replies: list[tuple[str, dict]] = []
        self.errors: list[dict] = []

    def __enter__(self) -> _Query:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def reply(self, key: object, payload: object, **_: object) -> None:
        data = payload.to_bytes() if hasattr(payload, "to_bytes") else payload
        self.replies.append((str(key), wire.decode(data)))

    def reply_err(self, payload: bytes, **_: object) -> None:
        self.errors.append(wire.decode(payload))


def _queries(owns: list[str] | None = None) -> tuple[Queries, Registry]:
    cfg = DaemonConfig(listen=[], id="q-unit", owns=owns or ["**"])
    cfg.validate()
    reg = Registry(cfg.prefix, cfg.owns, cfg.limits)
    return Queries(reg, cfg, status=lambda: {"v": 1, "id": cfg.id}), reg


def _ask(handler, key: str, body: dict | bytes | None = None) -> _Query:
    q = _Query(key, body)
    handler(q)
    return q


def test_lifecycle_handlers_answer_from_the_registry() -> None:
    qs, reg = _queries()
    create = {"v": 1, "kind": KIND, "config": {"n": 2}}
    q = _ask(qs.on_create, "frisch/a/x/@create", create)
    assert q.errors == [] and q.replies[0][0] == "frisch/a/x/@create"
    assert q.replies[0][1]["created"] is True and q.replies[0][1]["daemon"] == "q-unit"
    assert "a/x" in reg and reg.counters["creates"] == 1
    # exist_ok with the same config is not an error; without it, it is
    q = _ask(qs.on_create, "frisch/a/x/@create", {**create, "exist_ok": True})
    assert q.replies[0][1]["created"] is False
    q = _ask(qs.on_create, "frisch/a/x/@create", create)
    assert [e["code"] for e in q.errors] == ["exists"]
    rows = estimators.get(KIND).simulate({"n": 2}, 30, np.random.default_rng(1))
    assert reg.get("a/x").ingest(rows, "p", 0) == (30, None)
    q = _ask(qs.on_stats, "frisch/a/*/@stats")
    assert q.replies[0][1]["samples"] == 30 and q.replies[0][1]["stream"]["publishers"] == {
        "p": 30}
    q = _ask(qs.on_config, "frisch/**/@config")
    assert q.replies[0][1]["config"]["n"] == 2
    q = _ask(qs.on_reset, "frisch/a/x/@reset")
    assert q.replies[0][1] == {"v": 1, "name": "a/x", "reset": True}
    assert reg.get("a/x").estimator.samples == 0
    q = _ask(qs.on_delete, "frisch/a/x/@delete")
    assert q.replies[0][1]["deleted"] is True and "a/x" not in reg
    q = _ask(qs.on_delete, "frisch/a/x/@delete")
    assert [e["code"] for e in q.errors] == ["unknown_session"]
    q = _ask(qs.on_status, "frisch/@daemon/q-unit/status")
    assert q.replies == [("frisch/@daemon/q-unit/status", {"v": 1, "id": "q-unit"})]
    assert reg.counters["queries"] == 9
    assert reg.error_codes == {"exists": 1, "unknown_session": 1}


def test_bad_requests_are_coded_errors_and_other_names_are_not_answered() -> None:
    qs, reg = _queries(owns=["mine/**"])
    assert [e["code"] for e in _ask(qs.on_create, "frisch/mine/x/@create", b"\xc1").errors] == [
        "bad_payload"]
    assert [e["code"] for e in _ask(qs.on_create, "frisch/mine/x/@create",
                                    {"v": 2, "kind": KIND}).errors] == ["bad_version"]
    assert [e["code"] for e in _ask(qs.on_create, "frisch/mine/x/@create",
                                    {"v": 1}).errors] == ["invalid_config"]
    assert [e["code"] for e in _ask(qs.on_create, "frisch/mine/*/@create",
                                    {"v": 1, "kind": KIND}).errors] == ["bad_name"]
    q = _ask(qs.on_create, "frisch/theirs/x/@create", {"v": 1, "kind": KIND})
    assert q.replies == [] and q.errors == [] and reg.counters["not_owned"] == 1
    assert len(reg) == 0


def test_a_failed_start_closes_what_it_opened_and_writes_no_snapshot(tmp_path) -> None:
    """The metrics port is taken: start() raises after zenoh, ingest, queryables and the
    publisher started; they are stopped again and the snapshot file is left alone."""
    import socket

    path = tmp_path / "s.snapshot"
    first = Daemon(DaemonConfig(id="start-a", listen=[], snapshot=str(path),
                                snapshot_interval=0))
    first.registry.add("keep", KIND, {"n": 2})
    first.snapshots.write("test")
    before = path.read_bytes()
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        d = Daemon(DaemonConfig(id="start-b", listen=[endpoint(free_port())],
                                snapshot=str(path), snapshot_interval=0,
                                metrics=f"127.0.0.1:{port}"))
        with pytest.raises(OSError):
            d.start()
    assert d.zsession is None                       # closed: the process can exit
    assert len(d.registry) == 1                     # restored before zenoh opened
    d.stop()                                        # harmless after a failed start
    assert path.read_bytes() == before


def test_stop_applies_queued_samples_before_the_final_snapshot(tmp_path) -> None:
    path = tmp_path / "s.snapshot"
    d = Daemon(DaemonConfig(id="stop-order", listen=[endpoint(free_port())],
                            snapshot=str(path), snapshot_interval=0)).start()
    try:
        d.registry.add("s", KIND, {"n": 2})
        rows = estimators.get(KIND).simulate({"n": 2}, 50, np.random.default_rng(2))
        # queued as if pulled from zenoh's channel: the worker applies them during stop()
        d.ingest.queue.append(("frisch/s/@samples", wire.encode_samples(rows, pub="p", seq=0)))
    finally:
        d.stop()
    rec = read_snapshot(str(path))["sessions"][0]
    assert rec["name"] == "s" and rec["samples"] == 50


def test_a_wildcard_solves_its_stale_sessions_in_batched_calls(monkeypatch):
    """Stale bbrf sessions of a wildcard get (per-session replies and ?bundle) are solved
    by ``estimate_many`` a chunk at a time, not one ``estimate()`` each, and the replies
    are what an exact query of each session gives."""
    q, reg = _queries()
    cls = estimators.get("bbrf")
    for i in range(20):
        reg.add(f"w/{i}", "bbrf", {"n": 3, "m": 20})
    rng = np.random.default_rng(4)
    singles = []
    monkeypatch.setattr(cls, "estimate", lambda self: singles.append(1) or 1 / 0)
    for bundle in (False, True):
        for i in range(20):
            reg.get(f"w/{i}").ingest(cls.simulate({"n": 3, "m": 20}, 45, rng), None, None)
        query = _Query("frisch/w/*/@estimate")
        if bundle:
            query.parameters = {"bundle": ""}
        q.on_estimate(query)
        assert not query.errors and singles == []
        got = (query.replies[0][1]["estimates"] if bundle
               else {k.split("/")[2]: body for k, body in query.replies})
        assert len(got) == 20
        monkeypatch.undo()
        for i in range(20):
            one = _ask(q.on_estimate, f"frisch/w/{i}/@estimate").replies[0][1]
            assert one["estimate"] == got[f"w/{i}" if bundle else str(i)]["estimate"]
        monkeypatch.setattr(cls, "estimate", lambda self: singles.append(1) or 1 / 0)
