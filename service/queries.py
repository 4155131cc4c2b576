"""The daemon's queryables: one ``**`` queryable per channel serves every session.

``@estimate`` replies once per matching session from cached bytes (query
parameters ``history=N``: the last N published estimates, and ``max_age=S``:
a reply built up to S seconds ago is acceptable, separated by ``;``).
``@create``, ``@delete``, ``@reset`` address one concrete name; ``@config``
and ``@stats`` accept wildcards; ``@daemon/<id>/status`` answers the
daemon's status. Errors are ``reply_err`` with a machine-readable code.
(1000 per-session queryables measured 20x slower here than one ``**`` each.)

Every ``on_<channel>`` method is a complete handler (counting, error replies)
that can be called without a network, with any object that has ``key_expr``,
``parameters``, ``payload``, ``reply``, ``reply_err`` and ``with`` support.
"""

from __future__ import annotations

import json
import time
import traceback
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from typing import Any

import zenoh

from frisch import estimators, wire

from . import logs
from .config import DaemonConfig
from .errors import DaemonError
from .handoff import Handoff
from .inbox import QueryInbox
from .parameters import flag_param, float_param, int_param, items, param
from .registry import Registry
from .replies import (
    JSON,
    MSGPACK,
    as_json,
    cached_replies,
    describe,
    encode_body,
    estimate_body,
    estimate_bundle,
    session_config,
)
from .session import SLOW_ESTIMATE, Session
from .sources import split_source
from .wildcards import WildcardReplies

MAX_AGE_LIMIT = 3600.0     # seconds: the largest ?max_age= an estimate query may ask for

LIFECYCLE = ("create", "delete", "reset", "config", "stats")
#: lifecycle arguments that are not config keys when given as selector parameters
REQUEST_KEYS = ("kind", "exist_ok", "config", "v")


class Queries:
    """The queryables of one daemon, answering from ``registry``.

    ``status`` is called for every ``@daemon/<id>/status`` query (the daemon
    assembles it from all its parts); ``observe(channel, seconds)``, when given,
    is told how long each declared handler took (the latency histogram).
    """

    def __init__(self, registry: Registry, config: DaemonConfig,
                 status: Callable[[], dict[str, Any]],
                 observe: Callable[[str, float], None] | None = None,
                 handoff: Handoff | None = None) -> None:
        self.registry = registry
        self.observe = observe
        self.handoff = handoff if handoff is not None else Handoff()   # handlers in flight
        self.daemon_id = config.id
        self.prefix = config.prefix
        self.max_payload_bytes = config.limits.max_payload_bytes
        self._status = status
        self._entities: list[Any] = []
        self.inbox: QueryInbox | None = None   # inline_queries: @estimate through a channel
        self._inline = config.inline_queries
        #: the exact replies of repeated wildcards, refreshed from the change journal
        self.wildcards = WildcardReplies(registry.journal, config.id)

    # -------------------------------------------------------------- lifecycle
    def declare(self, z: zenoh.Session) -> None:
        """Declare every queryable on ``z`` (``@estimate`` first, status last)."""
        p = self.prefix
        estimate = self._timed("estimate", self.on_estimate)
        if self._inline:
            # answered by the loops that hold the GIL, at their pauses (.inbox)
            self.inbox = QueryInbox(estimate, self.cheap_estimate)
            self.inbox.declare(z, wire.channel_key(p, "**", "estimate"))
            self.handoff.inbox = self.inbox
        else:
            self._entities.append(z.declare_queryable(wire.channel_key(p, "**", "estimate"),
                                                      estimate))
        for channel in LIFECYCLE:
            handler = self._timed(channel, getattr(self, f"on_{channel}"))
            self._entities.append(z.declare_queryable(wire.channel_key(p, "**", channel),
                                                      handler))
        self._entities.append(z.declare_queryable(wire.daemon_key(p, self.daemon_id, "status"),
                                                  self._timed("status", self.on_status)))

    def _timed(self, channel: str, handler: Callable[[zenoh.Query], None]
               ) -> Callable[[zenoh.Query], None]:
        """``handler`` counted in flight (:class:`.Handoff`) and timed (``observe``)."""
        observe = self.observe
        in_flight = self.handoff.handler

        def timed(query: zenoh.Query) -> None:
            with in_flight():
                t0 = time.perf_counter()
                try:
                    handler(query)
                finally:
                    if observe is not None:
                        observe(channel, time.perf_counter() - t0)
        return timed

    def undeclare(self) -> None:
        inbox, self.inbox = self.inbox, None
        if inbox is not None:
            self.handoff.inbox = None
            inbox.stop()
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:
                pass
        self._entities = []

    # --------------------------------------------------------------- handlers
    def on_estimate(self, query: zenoh.Query) -> None:
        reg = self.registry
        reg.counters["queries"] += 1
        with query:
            try:
                key = str(query.key_expr)
                params = query.parameters
                history = int_param(params, "history", 0)
                max_age = float_param(params, "max_age", 0.0, MAX_AGE_LIMIT)
                fmt = wire.reply_format(params)
                if flag_param(params, "bundle"):
                    if history:
                        raise DaemonError("bad_parameter", "bundle does not take history")
                    matched = reg.matching(key, "estimate")
                    if matched:        # one reply for all, on the query's own key expression
                        with self._stretch(matched):
                            payload, enc = estimate_bundle(matched, self.daemon_id, max_age,
                                                           fmt, self.wildcards.exact(
                                                               key, matched, max_age))
                            query.reply(query.key_expr, payload, encoding=enc)
                    return
                matched, keys = reg.matching_keys(key, "estimate")
                with self._stretch(matched):
                    # every reply is built before the first is sent (cached_replies)
                    if history:
                        replies = [encode_body(estimate_body(s, self.daemon_id, history), fmt)
                                   for s in matched]
                    else:
                        cached = (self.wildcards.exact(key, matched, max_age)
                                  or cached_replies(matched, self.daemon_id, max_age))
                        if fmt != "json":     # the cached payloads as they are
                            for keyexpr, c in zip(keys, cached, strict=True):
                                query.reply(keyexpr, c.payload, encoding=MSGPACK)
                            return
                        replies = [(as_json(c.payload), JSON) for c in cached]
                    for keyexpr, (payload, enc) in zip(keys, replies, strict=True):
                        query.reply(keyexpr, payload, encoding=enc)
            except (DaemonError, wire.WireError) as exc:
                self._reply_err(query, exc.code, exc.message)
            except Exception as exc:
                reg.count_error("internal")
                logs.log("internal_error", "error", code="internal", message=repr(exc),
                         trace=traceback.format_exc(limit=3))
                self._reply_err(query, "internal", repr(exc))

    def status(self) -> dict[str, Any]:
        """The ``queries`` part of the daemon's status: who answered ``@estimate`` queries."""
        inbox = self.inbox
        wildcards = {"wildcards": self.wildcards.status()}
        if inbox is None:
            return {"queries": {"inline_queries": self._inline, **wildcards}}
        return {"queries": {"inline_queries": True, **inbox.status(), **wildcards}}

    def cheap_estimate(self, query: zenoh.Query) -> bool:
        """Whether a loop may answer ``query`` at its pause (:mod:`.inbox`): it matches one
        session, whose estimate is not timed at ``SLOW_ESTIMATE`` or more. A wildcard over
        many goes to the inbox's thread: its replies (1 000 take ~13 ms) would hold up
        ingest for all sessions, and as an urgent handler (:meth:`.Handoff.urgent`) it gets
        half of the loops' time anyway; answered inline, ``wildcard-busy``'s per-session
        variants had stalls of ~100 ms (docs/figures.md)."""
        try:
            matched = self.registry.matching(str(query.key_expr), "estimate")
        except Exception:           # on_estimate replies the error; cheap to do
            return True
        return len(matched) <= 1 and all(s.estimate_cost < SLOW_ESTIMATE for s in matched)

    def _stretch(self, matched: list[Session]) -> AbstractContextManager[None]:
        """Urgent (:meth:`.Handoff.urgent`: ingest and publications wait for it) when the
        reply covers more than one session: each ``reply`` gives the GIL back, and retaking
        it against a busy loop cost ~100-300 µs a reply, 1 000 replies 0.3 s."""
        return self.handoff.urgent() if len(matched) > 1 else nullcontext()

    def on_create(self, query: zenoh.Query) -> None:
        self._guarded(query, self._create)

    def on_delete(self, query: zenoh.Query) -> None:
        self._guarded(query, self._delete)

    def on_reset(self, query: zenoh.Query) -> None:
        self._guarded(query, self._reset)

    def on_config(self, query: zenoh.Query) -> None:
        self._guarded(query, self._config)

    def on_stats(self, query: zenoh.Query) -> None:
        self._guarded(query, self._stats)

    def on_status(self, query: zenoh.Query) -> None:
        def status(q: zenoh.Query) -> None:
            payload, enc = encode_body(self._status(), wire.reply_format(q.parameters))
            q.reply(wire.daemon_key(self.prefix, self.daemon_id, "status"), payload,
                    encoding=enc)

        self._guarded(query, status)

    # ------------------------------------------------------------- the work
    def _create(self, query: zenoh.Query) -> None:
        name = self._concrete_name(query, "create")
        if name is None:
            return
        req = self._request(query)
        kind = req.get("kind")
        if not isinstance(kind, str):
            raise DaemonError("invalid_config", "kind: required (a string)")
        config = req.get("config", {})
        if not isinstance(config, dict):
            raise DaemonError("invalid_config", "config must be a map")
        exist_ok = req.get("exist_ok")
        exist_ok = False if exist_ok is None else exist_ok
        if not isinstance(exist_ok, bool):
            raise DaemonError("bad_parameter", f"exist_ok must be true or false, got "
                                               f"{exist_ok!r}")
        existing = self.registry.get(name)
        if existing is not None and exist_ok:
            est_config, source = split_source(config, self.prefix)
            try:
                normalized = estimators.create(kind, **est_config).config.to_dict()
            except estimators.EstimatorError as exc:
                raise DaemonError(exc.code, str(exc)) from None
            except TypeError as exc:
                raise DaemonError("invalid_config", str(exc)) from None
            if source:
                normalized.update(source)
            if existing.kind == kind and session_config(existing) == normalized:
                self._reply(query, name, "create",
                            describe(existing, self.daemon_id, created=False))
                return
        sess = self.registry.add(name, kind, config)
        logs.log("session_created", session=name, kind=kind)
        self._reply(query, name, "create", describe(sess, self.daemon_id, created=True))

    def _delete(self, query: zenoh.Query) -> None:
        name = self._concrete_name(query, "delete")
        if name is None:
            return
        sess = self.registry.remove(name)
        logs.log("session_deleted", session=name)
        self._reply(query, name, "delete", {"v": wire.VERSION, "name": name, "deleted": True,
                                            "samples": sess.estimator.samples})

    def _reset(self, query: zenoh.Query) -> None:
        name = self._concrete_name(query, "reset")
        if name is None:
            return
        sess = self.registry.get(name)
        if sess is None:
            raise DaemonError("unknown_session", f"no session {name!r}")
        sess.reset()
        logs.log("session_reset", session=name)
        self._reply(query, name, "reset", {"v": wire.VERSION, "name": name, "reset": True})

    def _config(self, query: zenoh.Query) -> None:
        for sess in self.registry.matching(str(query.key_expr), "config"):
            self._reply(query, sess.name, "config", describe(sess, self.daemon_id))

    def _stats(self, query: zenoh.Query) -> None:
        for sess in self.registry.matching(str(query.key_expr), "stats"):
            with sess.lock:
                info = sess.stream_info()
                samples = sess.estimator.samples
            self._reply(query, sess.name, "stats", {"v": wire.VERSION, "name": sess.name,
                                                    "kind": sess.kind, "samples": samples,
                                                    "stream": info, "daemon": self.daemon_id})

    # ---------------------------------------------------------------- helpers
    def _guarded(self, query: zenoh.Query, handler: Callable[[zenoh.Query], None]) -> None:
        """Run a lifecycle handler: DaemonError / WireError -> reply_err with its code."""
        self.registry.counters["queries"] += 1
        with query:
            try:
                wire.reply_format(query.parameters)     # a bad format: before any work
                handler(query)
            except (DaemonError, wire.WireError) as exc:
                self._reply_err(query, exc.code, exc.message)
            except Exception as exc:
                self.registry.count_error("internal")
                logs.log("internal_error", "error", code="internal", message=repr(exc),
                         key=str(query.key_expr), trace=traceback.format_exc(limit=3))
                self._reply_err(query, "internal", repr(exc))

    def _reply_err(self, query: zenoh.Query, code: str, message: str) -> None:
        """An error reply, in JSON when the query asked ``format=json`` (else msgpack)."""
        self.registry.count_error(code)
        logs.log("request_error", "warn", limit_key=(str(query.key_expr), code),
                 key=str(query.key_expr), code=code, message=message)
        body = {"v": wire.VERSION, "code": code, "message": message}
        if param(query.parameters, "format") == "json":
            query.reply_err(wire.encode_json(body), encoding=JSON)
        else:
            query.reply_err(wire.encode(body), encoding=MSGPACK)

    def _reply(self, query: zenoh.Query, name: str, channel: str, body: dict[str, Any]) -> None:
        payload, enc = encode_body(body, wire.reply_format(query.parameters))
        query.reply(wire.channel_key(self.prefix, name, channel), payload, encoding=enc)

    def _concrete_name(self, query: zenoh.Query, channel: str) -> str | None:
        """Name addressed by a lifecycle query, or None when another daemon owns it.

        A daemon that does not own the name stays silent (and counts it), so
        shards and replicas never send bystander errors; the client turns "no
        reply" into ``not_owned`` or ``no_daemon`` using the liveliness tokens.
        """
        key = str(query.key_expr)
        found = wire.split_channel_key(self.prefix, key)
        if found is None or found[1] != channel:
            raise DaemonError("bad_name", f"cannot parse a session name from {key!r}")
        name = found[0]
        try:
            wire.check_name(name)
        except ValueError as exc:
            raise DaemonError("bad_name", str(exc)) from None
        if not self.registry.owns(name):
            self.registry.counters["not_owned"] += 1
            logs.log("not_owned", "debug", session=name, code="not_owned")
            return None
        return name

    def _request(self, query: zenoh.Query) -> dict[str, Any]:
        """A lifecycle request: the payload (msgpack or JSON) and the selector parameters.

        ``@create?kind=bbrf;n=3;m=20;exist_ok=true``: ``kind`` and ``exist_ok``
        are request fields, every other parameter (but ``format``, ``history``,
        ``max_age``) a config key, its value parsed as JSON where it parses. A
        parameter overrides the same field or config key of the payload.
        """
        req = self._payload(query)
        args = wire.selector_arguments(items(query.parameters))
        if not args:
            return req
        req = dict(req)
        config = dict(req.get("config") or {}) if isinstance(req.get("config", {}), dict) \
            else req.get("config")
        for key, value in args.items():
            if key == "config":
                if not isinstance(value, dict) or not isinstance(config, dict):
                    raise DaemonError("invalid_config", "config must be a map")
                config.update(value)
            elif key in REQUEST_KEYS:
                req[key] = value
            elif isinstance(config, dict):
                config[key] = value
        req["config"] = config
        return req

    def _payload(self, query: zenoh.Query) -> dict[str, Any]:
        if query.payload is None:
            return {}
        raw = query.payload.to_bytes()
        if len(raw) > self.max_payload_bytes:
            raise DaemonError("too_large", f"payload of {len(raw)} bytes exceeds "
                                           f"max_payload_bytes={self.max_payload_bytes}")
        if not raw:
            return {}
        enc = str(query.encoding) if getattr(query, "encoding", None) is not None else ""
        if raw[0] not in wire.MSGPACK_MAP_FIRST_BYTES and (
                enc.startswith(("application/json", "text/json", "text/plain"))
                or raw.lstrip()[:1] == b"{"):
            try:
                obj = json.loads(raw.decode("utf-8"))
            except (UnicodeDecodeError, ValueError, RecursionError) as exc:
                raise DaemonError("bad_payload", f"request payload is not valid JSON: "
                                                 f"{exc}") from None
        else:
            obj = wire.decode(raw)
        if not isinstance(obj, dict):
            raise DaemonError("bad_payload", "request payload must be a map")
        if obj.get("v", wire.VERSION) != wire.VERSION:
            raise DaemonError("bad_version", f"unsupported schema version {obj.get('v')!r}")
        return obj
