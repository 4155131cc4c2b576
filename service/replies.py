"""Reply bodies about one session, shared by the queryables and the publisher.

An ``@estimate`` reply and an estimate publication are the same body; its
encoded bytes are cached on the session (``Session.reply_cache``) by
whichever builds it first, so a quiet session is encoded once, not once per
query.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import zenoh

from frisch import wire

from .prime import pass_chunks, prime
from .session import Session

#: the zenoh encodings of everything the daemon sends (built once)
MSGPACK = zenoh.Encoding(wire.MSGPACK_ENCODING)
JSON = zenoh.Encoding(wire.JSON_ENCODING)
ENCODINGS = {"msgpack": MSGPACK, "json": JSON}


def encode_body(body: Any, fmt: str = "msgpack") -> tuple[bytes, zenoh.Encoding]:
    """A reply body in ``fmt`` (``msgpack`` or ``json``) with its zenoh encoding."""
    if fmt == "json":
        return wire.encode_json(body), JSON
    return wire.encode(body), MSGPACK


def as_json(payload: zenoh.ZBytes) -> bytes:
    """A cached msgpack reply as the same body in JSON (``?format=json``)."""
    return wire.encode_json(wire.decode(payload.to_bytes()))


def estimate_body(sess: Session, daemon_id: str, history: int = 0) -> dict[str, Any]:
    """``{v, name, kind, daemon, time, estimate[, history]}``; the last ``history`` kept."""
    est = sess.current_estimate()
    hist = None
    if history > 0:
        with sess.lock:
            hist = list(sess.history)[-history:]
    body = {"v": wire.VERSION, "name": sess.name, "kind": sess.kind,
            "daemon": daemon_id, "time": time.time(), "estimate": est}
    if hist is not None:
        body["history"] = hist
    return body


def estimate_payload(sess: Session, daemon_id: str, max_age: float = 0.0) -> zenoh.ZBytes:
    """The encoded estimate reply, re-encoded only when the session changed.

    A wildcard get over 1000 quiet sessions then costs 1000 replies, not
    1000 estimate copies and encodings (and not 1000 copies of the bytes
    into zenoh: the cache holds a ``ZBytes``). ``time`` in the body is when
    the reply was built. With ``max_age > 0`` (the ``?max_age=S`` query
    parameter) a cached reply built at most that many seconds ago is served
    even if samples arrived since: a monitor polling 1000 busy sessions
    then reads what the publisher already built instead of solving 1000
    estimates inside its query. The reply's ``samples`` and ``stream``
    say which samples it covers.
    """
    tag = sess.tag()                 # read before building: the cache is never staler
    cached = sess.reply_cache
    if _fresh(cached, tag, max_age):
        return cached[1]                 # type: ignore[index]
    payload = zenoh.ZBytes(wire.encode(estimate_body(sess, daemon_id)))
    sess.reply_cache = (tag, payload, time.monotonic())
    return payload


def _fresh(cached: tuple | None, tag: tuple, max_age: float, now: float | None = None) -> bool:
    """Whether a cached reply ``(tag, payload, built at)`` serves a query for ``tag``."""
    return cached is not None and (cached[0] == tag or (
        max_age > 0.0 and (time.monotonic() if now is None else now) - cached[2] <= max_age))


def estimate_payloads(sessions: Sequence[Session], daemon_id: str, max_age: float = 0.0
                      ) -> list[zenoh.ZBytes]:
    """:func:`estimate_payload` of every one of ``sessions`` (a wildcard's replies).

    One look at each cached reply; the sessions whose cached reply would not do,
    of a kind with a batched solve (``bbrf``), are solved in batched calls first
    (:func:`.prime`, a chunk at a time: the same numbers, a fraction of the cost
    of one ``estimate()`` each), and only those are built and encoded. Every
    payload is built before the caller sends the first: each send gives the GIL
    back, and samples applied meanwhile would make the next sessions stale
    again.
    """
    now = time.monotonic()
    out: list[zenoh.ZBytes | None] = []
    stale: list[int] = []
    for i, sess in enumerate(sessions):
        cached = sess.reply_cache
        if _fresh(cached, sess.tag(), max_age, now):
            out.append(cached[1])                # type: ignore[index]
        else:
            out.append(None)
            stale.append(i)
    if stale:
        for chunk in pass_chunks([sessions[i] for i in stale]):
            if len(chunk) > 1:
                prime(chunk)
        for i in stale:
            out[i] = estimate_payload(sessions[i], daemon_id, max_age)
    return out                               # type: ignore[return-value]


def estimate_bundle(sessions: Sequence[Session], daemon_id: str, max_age: float = 0.0,
                    fmt: str = "msgpack") -> tuple[bytes, zenoh.Encoding]:
    """One reply carrying the estimate replies of ``sessions`` (``?bundle``).

    ``{count, v, daemon, estimates: {name: <the session's @estimate reply body>}}``
    (``count`` first, so a client can read it without decoding the bodies).
    In msgpack the bodies are the cached reply bytes spliced in as they are
    (no decode, no re-encode), so a bundle of 1 000 quiet sessions costs one
    ``reply`` instead of 1 000 (each of which gives the GIL back and waits to
    take it again while ingest runs).
    """
    payloads = estimate_payloads(sessions, daemon_id, max_age)
    if fmt == "json":
        return wire.encode_json({
            "count": len(sessions), "v": wire.VERSION, "daemon": daemon_id,
            "estimates": {s.name: wire.decode(p.to_bytes())
                          for s, p in zip(sessions, payloads, strict=True)}}), JSON
    enc = wire.encode
    bodies = [(s.name, p.to_bytes()) for s, p in zip(sessions, payloads, strict=True)]
    return wire.encode_map([("count", enc(len(sessions))), ("v", enc(wire.VERSION)),
                            ("daemon", enc(daemon_id)),
                            ("estimates", wire.encode_map(bodies))]), MSGPACK


def session_config(sess: Session) -> dict[str, Any]:
    """The normalised estimator config plus the session's own keys (``source``...)."""
    config = sess.estimator.config.to_dict()
    if sess.source:
        config.update(sess.source)
    return config


def describe(sess: Session, daemon_id: str, **extra: Any) -> dict[str, Any]:
    """The ``@create`` / ``@config`` reply: kind and normalised config."""
    return {"v": wire.VERSION, "name": sess.name, "kind": sess.kind,
            "config": session_config(sess), "daemon": daemon_id,
            "created_at": sess.created, **extra}


def without_stream(est: dict[str, Any]) -> dict[str, Any]:
    """An estimate as kept in the history ring: stream counters reduced to a row count."""
    out = dict(est)
    stream = out.pop("stream", None)
    if stream:
        out["stream_samples"] = stream.get("samples")
    return out
