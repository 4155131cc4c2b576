"""Reply bodies about one session, shared by the queryables and the publisher.

An ``@estimate`` reply and an estimate publication are the same body; its
encoded bytes are cached on the session (``Session.reply_cache``) by
whichever builds it first, so a quiet session is encoded once, not once per
query.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, NamedTuple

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


class CachedReply(NamedTuple):
    """A session's last encoded estimate reply (``Session.reply_cache``)."""

    tag: tuple[int, int, int]    #: the session's :meth:`.Session.tag` when it was built
    payload: zenoh.ZBytes        #: the reply, as zenoh sends it (no copy per reply)
    built: float                 #: ``time.monotonic()`` when it was built (``max_age``)
    entry: bytes                 #: the session's pair in a ``?bundle``'s ``estimates`` map


def cache_reply(sess: Session, tag: tuple[int, int, int], encoded: bytes) -> zenoh.ZBytes:
    """Keep ``encoded`` (``sess``'s estimate reply at ``tag``) as its cached reply."""
    payload = zenoh.ZBytes(encoded)
    sess.reply_cache = CachedReply(tag, payload, time.monotonic(),
                                   wire.map_entry(sess.name, encoded))
    return payload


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
    if cached is not None and (cached.tag == tag or _young(cached, max_age)):
        return cached.payload
    return cache_reply(sess, tag, wire.encode(estimate_body(sess, daemon_id)))


def _young(cached: CachedReply, max_age: float, now: float | None = None) -> bool:
    """Whether ``cached`` was built at most ``max_age`` seconds ago (``max_age > 0``)."""
    return max_age > 0.0 and (time.monotonic() if now is None else now) - cached.built <= max_age


def cached_replies(sessions: Sequence[Session], daemon_id: str, max_age: float = 0.0
                   ) -> list[CachedReply]:
    """A fresh cached reply (:func:`estimate_payload`) of every one of ``sessions``.

    One look at each cached reply; the sessions whose cached reply would not do,
    of a kind with a batched solve (``bbrf``), are solved in batched calls first
    (:func:`.prime`, a chunk at a time: the same numbers, a fraction of the cost
    of one ``estimate()`` each), and only those are built and encoded. Every
    reply is built before the caller sends the first: each send gives the GIL
    back, and samples applied meanwhile would make the next sessions stale
    again.
    """
    out: list[CachedReply | None] = [s.reply_cache for s in sessions]
    # one comprehension (1 000 sessions: ~0.5 ms here); a repeated exact wildcard checks
    # only the sessions that changed (.wildcards). The age first: a young reply needs
    # no tag (max_age polls of many sessions); without max_age, every tag is compared
    oldest = time.monotonic() - max_age if max_age > 0.0 else float("inf")
    stale = [i for i, (s, c) in enumerate(zip(sessions, out, strict=True))
             if c is None or (c.built < oldest and c.tag != s.tag())]
    if stale:
        for chunk in pass_chunks([sessions[i] for i in stale]):
            if len(chunk) > 1:
                prime(chunk)
        for i in stale:
            sess = sessions[i]
            estimate_payload(sess, daemon_id, max_age)
            out[i] = sess.reply_cache
    return out                               # type: ignore[return-value]


def estimate_bundle(sessions: Sequence[Session], daemon_id: str, max_age: float = 0.0,
                    fmt: str = "msgpack", replies: Sequence[CachedReply] | None = None
                    ) -> tuple[bytes, zenoh.Encoding]:
    """One reply carrying the estimate replies of ``sessions`` (``?bundle``).

    ``{count, v, daemon, estimates: {name: <the session's @estimate reply body>}}``
    (``count`` first, so a client can read it without decoding the bodies).
    In msgpack the map's pairs are the cached replies' entries, name and reply
    already encoded (:class:`CachedReply`), joined as they are: no decode, no
    re-encode, no copy out of zenoh's bytes, so a bundle of 1 000 quiet sessions
    costs one join and one ``reply`` instead of 1 000 replies (each of which gives
    the GIL back and waits to take it again while ingest runs).
    """
    if replies is None:             # else the caller's (exact ones: .wildcards)
        replies = cached_replies(sessions, daemon_id, max_age)
    if fmt == "json":
        return wire.encode_json({
            "count": len(sessions), "v": wire.VERSION, "daemon": daemon_id,
            "estimates": {s.name: wire.decode(c.payload.to_bytes())
                          for s, c in zip(sessions, replies, strict=True)}}), JSON
    enc, entry = wire.encode, wire.map_entry
    # the estimates map's pairs are spliced in after its header: one join, so the bodies
    # are copied once (each copy of ~0.7 MB costs ~0.4 ms of page faults on this machine)
    return b"".join([wire.map_header(4), entry("count", enc(len(sessions))),
                     entry("v", enc(wire.VERSION)), entry("daemon", enc(daemon_id)),
                     entry("estimates", wire.map_header(len(replies))),
                     *[c.entry for c in replies]]), MSGPACK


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
