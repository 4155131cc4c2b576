"""frischd: many named estimator sessions behind one zenoh session.

Data flow: publisher -> zenoh -> the one wildcard samples subscriber (a zenoh
thread) -> decode and validate -> session lock -> ``estimator.update`` ->
throttled publication by the publisher thread. Queries read a consistent copy
of the estimate under the same lock. One ``**`` queryable per channel serves
every session (1000 per-session queryables measured 20x slower here).
"""

from __future__ import annotations

import importlib
import os
import socket
import sys
import threading
import time
import traceback
from typing import Any

import zenoh

from frisch import estimators, wire

from . import logs
from .config import DaemonConfig
from .errors import DaemonError
from .estimate_queries import EstimateQueries
from .ingest import IngestWorker
from .limits import LimitError, check_config
from .metrics import Metrics
from .publisher import publish_loop
from .session import Session
from .snapshot import Snapshotter

MATCH_CACHE_SIZE = 256     # distinct (key expression, channel) wildcard answers kept


class Daemon(EstimateQueries):
    """The daemon's state and zenoh entities. ``start()``, then ``stop()``."""

    def __init__(self, config: DaemonConfig) -> None:
        config.validate()
        self.cfg = config
        self.prefix = config.prefix
        self.sessions: dict[str, Session] = {}
        self._by_samples_key: dict[str, Session] = {}
        self._reg_lock = threading.RLock()
        self._generation = 0       # bumps on every add/remove: invalidates _match_cache
        self._match_cache: dict[tuple[str, str], tuple[int, list[Session]]] = {}
        self._owns = [zenoh.KeyExpr(f"{self.prefix}/{o}") for o in config.owns]
        self.counters: dict[str, Any] = {
            "messages": 0, "samples": 0, "queries": 0, "publications": 0,
            "errors": 0, "creates": 0, "deletes": 0, "not_owned": 0,
        }
        self.error_codes: dict[str, int] = {}
        self.started = time.time()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.zsession: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._samples_sub: Any = None
        self.ingest = IngestWorker(self)
        self.hooks_before_start: list = []  # callables(daemon) run before zenoh opens
        self.hooks_after_start: list = []   # callables(daemon) run at the end of start()
        self.hooks_before_stop: list = []   # callables(daemon) run first in stop()
        self.hooks_after_stop: list = []    # callables(daemon) run once nothing can arrive
        self.status_extras: list = [self._ingest_status]  # callables() -> dict for status()
        self.state_bytes = 0                # estimator state of all sessions, at creation
        self.publish_lag = 0.0              # last publish pass: max(publish time - update)
        self.publish_cycle = 0.0            # last publish pass: seconds it took
        self.metrics = Metrics(self).attach()
        self.snapshots = (Snapshotter(self, config.snapshot, config.snapshot_interval).attach()
                          if config.snapshot else None)

    # ================================================================ lifecycle
    def start(self) -> Daemon:
        logs.set_level(self.cfg.log_level)
        if self.cfg.switch_interval > 0:
            # Queries wait for the GIL while the ingest worker runs; CPython's 5 ms
            # default showed as query p99 of 5-9 ms under load (0.5 ms: ~2 ms).
            sys.setswitchinterval(self.cfg.switch_interval)
        for hook in self.hooks_before_start:
            hook(self)
        z = zenoh.open(self.cfg.zenoh_config())
        self.zsession = z
        p = self.prefix
        # samples go into a bounded channel in Rust (no GIL per sample); the ingest
        # worker pulls it in bulk (see service.ingest)
        self._samples_sub = z.declare_subscriber(
            wire.channel_key(p, "**", "samples"),
            zenoh.handlers.FifoChannel(self.cfg.limits.max_channel_messages))
        self.ingest.attach(self._samples_sub.handler)
        self.ingest.start()
        self._entities = [
            z.declare_queryable(wire.channel_key(p, "**", "estimate"), self._on_estimate),
            z.declare_queryable(wire.channel_key(p, "**", "create"), self._guard(self._on_create)),
            z.declare_queryable(wire.channel_key(p, "**", "delete"), self._guard(self._on_delete)),
            z.declare_queryable(wire.channel_key(p, "**", "reset"), self._guard(self._on_reset)),
            z.declare_queryable(wire.channel_key(p, "**", "config"), self._guard(self._on_config)),
            z.declare_queryable(wire.channel_key(p, "**", "stats"), self._guard(self._on_stats)),
            z.declare_queryable(wire.daemon_key(p, self.cfg.id, "status"),
                                self._guard(self._on_status)),
            z.liveliness().declare_token(wire.daemon_key(p, self.cfg.id, "alive")),
        ]
        if self.cfg.publish_interval > 0:
            t = threading.Thread(target=self._publish_loop, name="frischd-publish", daemon=True)
            t.start()
            self._threads.append(t)
        for hook in self.hooks_after_start:
            hook(self)
        logs.log("daemon_started", id=self.cfg.id, mode=self.cfg.mode,
                 listen=",".join(self.cfg.listen), connect=",".join(self.cfg.connect),
                 prefix=p, owns=",".join(self.cfg.owns))
        return self

    def stop(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        # no new samples, then apply what is queued, so a final snapshot holds every row
        if self._samples_sub is not None:
            try:
                self._samples_sub.undeclare()
            except Exception:
                pass
            self._samples_sub = None
        self.ingest.stop()
        for hook in self.hooks_before_stop:
            try:
                hook(self)
            except Exception as exc:  # a failing hook must not keep the daemon up
                logs.log("stop_hook_failed", "error", message=str(exc))
        for t in self._threads:
            t.join(timeout=2.0)
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:
                pass
        self._entities = []
        if self.zsession is not None:
            self.zsession.close()
            self.zsession = None
        for hook in self.hooks_after_stop:
            try:
                hook(self)
            except Exception as exc:
                logs.log("stop_hook_failed", "error", message=str(exc))
        logs.log("daemon_stopped", id=self.cfg.id)

    def __enter__(self) -> Daemon:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # ================================================================ registry
    def owns(self, name: str) -> bool:
        ke = zenoh.KeyExpr(f"{self.prefix}/{name}")
        return any(o.includes(ke) for o in self._owns)

    def add_session(self, name: str, kind: str, config: dict[str, Any]) -> Session:
        """Create (validated); raises DaemonError. Also used by snapshot restore."""
        try:
            wire.check_name(name)
        except ValueError as exc:
            raise DaemonError("bad_name", str(exc)) from None
        self._check_limits(config)
        try:
            est = estimators.create(kind, **config)
        except estimators.EstimatorError as exc:
            raise DaemonError(exc.code, str(exc)) from None
        except TypeError as exc:
            raise DaemonError("invalid_config", str(exc)) from None
        if est.width > self.cfg.limits.max_width:
            raise DaemonError("limit_exceeded",
                              f"row width {est.width} exceeds max_width "
                              f"{self.cfg.limits.max_width}")
        return self.insert_session(name, est)

    def insert_session(self, name: str, est: estimators.Estimator, *,
                       state_bytes: int | None = None) -> Session:
        lim = self.cfg.limits
        for module in type(est).preload:     # here, not in the ingest worker's first update
            importlib.import_module(module)
        # the kind's arrays only (state() would also copy the config: 10x slower)
        size = est.state_nbytes() if state_bytes is None else state_bytes
        if size > lim.max_state_bytes:
            raise DaemonError("limit_exceeded", f"estimator state of {size} bytes exceeds "
                                                f"max_state_bytes={lim.max_state_bytes}")
        with self._reg_lock:
            if name in self.sessions:
                raise DaemonError("exists", f"session {name!r} exists")
            if len(self.sessions) >= lim.max_sessions:
                raise DaemonError("limit_exceeded",
                                  f"daemon holds max_sessions={lim.max_sessions} sessions")
            if self.state_bytes + size > lim.max_total_state_bytes:
                raise DaemonError("limit_exceeded",
                                  f"sessions hold {self.state_bytes} bytes of state; {size} more "
                                  f"exceeds max_total_state_bytes={lim.max_total_state_bytes}")
            sess = Session(name, est, history=self.cfg.history,
                           max_publishers=lim.max_publishers_per_session)
            sess.state_bytes = size
            self.state_bytes += size
            self.sessions[name] = sess
            self._generation += 1
            self._match_cache.clear()
            self._by_samples_key[wire.channel_key(self.prefix, name, "samples")] = sess
            self.counters["creates"] += 1
        return sess

    def remove_session(self, name: str) -> Session:
        with self._reg_lock:
            sess = self.sessions.pop(name, None)
            if sess is None:
                raise DaemonError("unknown_session", f"no session {name!r}")
            self._generation += 1
            self._match_cache.clear()       # and hold no reference to the deleted session
            self._by_samples_key.pop(wire.channel_key(self.prefix, name, "samples"), None)
            self.state_bytes -= sess.state_bytes
            self.counters["deletes"] += 1
        return sess

    def _check_limits(self, config: dict[str, Any]) -> None:
        try:
            check_config(config, self.cfg.limits)
        except LimitError as exc:
            raise DaemonError(exc.code, str(exc)) from None

    def matching(self, key_expr: str, channel: str) -> list[Session]:
        """Sessions whose ``<prefix>/<name>/@<channel>`` intersects ``key_expr``.

        A wildcard's answer is cached until a session is added or removed:
        monitors repeat the same subtree query, and 1000 ``intersects`` calls
        cost about 0.4 ms. The returned list is shared: do not modify it.
        """
        found = wire.split_channel_key(self.prefix, key_expr)
        if found is not None and found[1] == channel and not any(c in found[0] for c in "*$"):
            s = self.sessions.get(found[0])
            return [s] if s is not None else []
        with self._reg_lock:
            generation = self._generation
            cached = self._match_cache.get((key_expr, channel))
            if cached is not None and cached[0] == generation:
                return cached[1]
            candidates = list(self.sessions.values())
        if key_expr == wire.channel_key(self.prefix, "**", channel):
            out = candidates                            # every session: no matching needed
        else:
            qke = zenoh.KeyExpr(key_expr)
            out = [s for s in candidates if qke.intersects(self.keyexpr(s, channel))]
        with self._reg_lock:
            if generation == self._generation:
                if len(self._match_cache) >= MATCH_CACHE_SIZE:
                    self._match_cache.clear()
                self._match_cache[(key_expr, channel)] = (generation, out)
        return out

    def keyexpr(self, sess: Session, channel: str) -> zenoh.KeyExpr:
        """``<prefix>/<name>/@<channel>`` as a zenoh key expression, built once per session."""
        ke = sess.keyexprs.get(channel)
        if ke is None:
            ke = sess.keyexprs[channel] = zenoh.KeyExpr(
                wire.channel_key(self.prefix, sess.name, channel))
        return ke

    # ================================================================ samples
    def unknown_samples(self, key: str) -> None:
        """Samples for a name with no session: an error if we own the name, else not ours."""
        found = wire.split_channel_key(self.prefix, key)
        name = found[0] if found else key
        self.counters["messages"] -= 1
        if found is None or not self.owns(name):
            return
        self.counters["messages"] += 1
        self._count_error("unknown_session")
        logs.log("bad_samples", "warn", limit_key=(name, "unknown_session"),
                 session=name, code="unknown_session", message="no such session")

    def _count_error(self, code: str, count: int = 1) -> None:
        self.counters["errors"] += count
        self.error_codes[code] = self.error_codes.get(code, 0) + count

    # ================================================================ queries
    def _guard(self, handler):
        """Wrap a lifecycle handler: DaemonError -> reply_err with its code."""

        def run(query: zenoh.Query) -> None:
            self.counters["queries"] += 1
            with query:
                try:
                    handler(query)
                except DaemonError as exc:
                    self._reply_err(query, exc.code, exc.message)
                except wire.WireError as exc:
                    self._reply_err(query, exc.code, exc.message)
                except Exception as exc:
                    self._count_error("internal")
                    logs.log("internal_error", "error", code="internal", message=repr(exc),
                             key=str(query.key_expr), trace=traceback.format_exc(limit=3))
                    self._reply_err(query, "internal", repr(exc))

        return run

    def _reply_err(self, query: zenoh.Query, code: str, message: str) -> None:
        self._count_error(code)
        logs.log("request_error", "warn", limit_key=(str(query.key_expr), code),
                 key=str(query.key_expr), code=code, message=message)
        query.reply_err(wire.encode_error(code, message))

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
        if not self.owns(name):
            self.counters["not_owned"] += 1
            logs.log("not_owned", "debug", session=name, code="not_owned")
            return None
        return name

    def _payload(self, query: zenoh.Query) -> dict[str, Any]:
        if query.payload is None:
            return {}
        raw = query.payload.to_bytes()
        if len(raw) > self.cfg.limits.max_payload_bytes:
            raise DaemonError("too_large", f"payload of {len(raw)} bytes exceeds "
                                           f"max_payload_bytes={self.cfg.limits.max_payload_bytes}")
        if not raw:
            return {}
        obj = wire.decode(raw)
        if not isinstance(obj, dict):
            raise DaemonError("bad_payload", "request payload must be a map")
        if obj.get("v", wire.VERSION) != wire.VERSION:
            raise DaemonError("bad_version", f"unsupported schema version {obj.get('v')!r}")
        return obj

    def _on_create(self, query: zenoh.Query) -> None:
        name = self._concrete_name(query, "create")
        if name is None:
            return
        req = self._payload(query)
        kind = req.get("kind")
        if not isinstance(kind, str):
            raise DaemonError("invalid_config", "kind: required (a string)")
        config = req.get("config", {})
        if not isinstance(config, dict):
            raise DaemonError("invalid_config", "config must be a map")
        existing = self.sessions.get(name)
        if existing is not None and req.get("exist_ok"):
            normalized = estimators.create(kind, **config).config.to_dict()
            if existing.kind == kind and existing.estimator.config.to_dict() == normalized:
                self._reply(query, name, "create", self._describe(existing, created=False))
                return
        sess = self.add_session(name, kind, config)
        logs.log("session_created", session=name, kind=kind)
        self._reply(query, name, "create", self._describe(sess, created=True))

    def _describe(self, sess: Session, **extra: Any) -> dict[str, Any]:
        return {"v": wire.VERSION, "name": sess.name, "kind": sess.kind,
                "config": sess.estimator.config.to_dict(), "daemon": self.cfg.id,
                "created_at": sess.created, **extra}

    def _on_delete(self, query: zenoh.Query) -> None:
        name = self._concrete_name(query, "delete")
        if name is None:
            return
        sess = self.remove_session(name)
        logs.log("session_deleted", session=name)
        self._reply(query, name, "delete", {"v": wire.VERSION, "name": name, "deleted": True,
                                            "samples": sess.estimator.samples})

    def _on_reset(self, query: zenoh.Query) -> None:
        name = self._concrete_name(query, "reset")
        if name is None:
            return
        sess = self.sessions.get(name)
        if sess is None:
            raise DaemonError("unknown_session", f"no session {name!r}")
        sess.reset()
        logs.log("session_reset", session=name)
        self._reply(query, name, "reset", {"v": wire.VERSION, "name": name, "reset": True})

    def _on_config(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        for sess in self.matching(key, "config"):
            self._reply(query, sess.name, "config", self._describe(sess))

    def _on_stats(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        for sess in self.matching(key, "stats"):
            with sess.lock:
                info = sess.stream_info()
                samples = sess.estimator.samples
            self._reply(query, sess.name, "stats", {"v": wire.VERSION, "name": sess.name,
                                                    "kind": sess.kind, "samples": samples,
                                                    "stream": info, "daemon": self.cfg.id})

    def _reply(self, query: zenoh.Query, name: str, channel: str, body: dict[str, Any]) -> None:
        query.reply(wire.channel_key(self.prefix, name, channel), wire.encode(body))

    def status(self) -> dict[str, Any]:
        now = time.time()
        with self._reg_lock:
            n_sessions = len(self.sessions)
        return {
            "v": wire.VERSION, "id": self.cfg.id, "mode": self.cfg.mode, "prefix": self.prefix,
            "owns": list(self.cfg.owns), "uptime": now - self.started, "sessions": n_sessions,
            "pid": os.getpid(), "host": socket.gethostname(),
            "counters": dict(self.counters), "error_codes": dict(self.error_codes),
            "limits": self.cfg.to_dict()["limits"], "time": now,
            **self._status_extras(),
        }

    def _ingest_status(self) -> dict[str, Any]:
        w = self.ingest
        return {"ingest": {"pending_messages": w.pending(),
                           "pending_bytes": w.bytes_in - w.bytes_out,
                           "backpressure_waits": w.waits, "passes": w.passes,
                           "busy_seconds": round(w.busy_seconds, 6)}}

    def _status_extras(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for extra in self.status_extras:
            try:
                out.update(extra())
            except Exception as exc:
                logs.log("status_extra_failed", "error", message=repr(exc))
        return out

    def _on_status(self, query: zenoh.Query) -> None:
        query.reply(wire.daemon_key(self.prefix, self.cfg.id, "status"),
                    wire.encode(self.status()))

    # ================================================================ publish
    def _publish_loop(self) -> None:
        publish_loop(self)
