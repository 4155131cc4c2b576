"""Throttled estimate publications for monitors.

A session is published when it changed since its last publication, at most every
``publish_interval`` seconds. A kind whose ``estimate()`` is slow is published
less often, so that its solve takes at most ~10% of the time between its
publications. Publication passes run in two places, one at a time:

* within each ingest pass (:meth:`Publisher.publish_changed`, called by the
  ingest worker with the sessions it updated, ``PUBLISH_EVERY`` at a time), so
  new samples reach the monitors within about one ingest pass, and the fresh
  reply is in the cache before the next exact query asks;
* in the publisher's own thread, ``LOOP_SPLIT`` times per ``publish_interval``,
  for the sessions no ingest pass published (throttled at the time, or changed
  by a reset or a restore). These passes take at most ``PUBLISH_SHARE`` of the
  daemon's CPU time.

Each publication also goes into the session's history ring, and its
encoded bytes become the cached reply to ``@estimate`` queries. Changed sessions
of a kind with a batched solve (``bbrf``) are solved a chunk at a time in one
call first (:mod:`.prime`), so their publications are cache lookups.

The same publications in JSON go to ``<prefix>/<name>/@estimate/json``, and
cost nothing while nobody subscribes there: one publisher on
``<prefix>/**/@estimate/json`` tells through its matching status (one call
per pass) whether any JSON subscriber exists at all. Only then does a pass
declare a JSON publisher per published session, lazily, and encode JSON for
those whose own matching status is true; when the last JSON subscriber
leaves, they are undeclared.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

import zenoh

from frisch import wire

from . import logs
from .config import DaemonConfig
from .handoff import Handoff
from .prime import batched, pass_chunks, prime
from .registry import Registry
from .replies import JSON, MSGPACK, cache_reply, estimate_body, without_stream
from .session import SLOW_ESTIMATE, Session

PUBLISH_SHARE = 0.2   # at most this fraction of wall time goes to the loop's publications
LOOP_SPLIT = 4        # the loop looks for due sessions LOOP_SPLIT times per publish_interval
YIELD_EVERY = 0.0003  # seconds of publishing between GIL yields while a query runs
# Declared @estimate publishers: a put through one costs ~1 µs, a session put ~10 µs in the
# daemon's session. But zenoh's declaration cost grows with the publishers already declared
# (66 µs each for the first 1 000, 550 µs at 5 000, measured 2026-12-17), so at most
# MAX_DECLARED sessions get one, at most DECLARE_PER_PASS new ones per pass; the others put.
MAX_DECLARED = 1024
DECLARE_PER_PASS = 32
PRUNE_EVERY = 100     # loops (~2.5 s at the default interval) between looks for deleted sessions


class Publisher:
    """Publishes changed sessions of ``registry`` on ``<prefix>/<name>/@estimate``.

    ``lag`` is the last pass's largest delay between an update and its
    publication, ``cycle`` the seconds that pass took (both for metrics).
    A ``publish_interval`` of 0 disables publications: ``start`` does nothing.
    """

    def __init__(self, registry: Registry, config: DaemonConfig,
                 handoff: Handoff | None = None) -> None:
        self.registry = registry
        self.handoff = handoff if handoff is not None else Handoff()   # when to yield the GIL
        self.daemon_id = config.id
        self.enabled = config.publish_interval > 0
        self.interval = (max(config.publish_interval, 1.0 / config.limits.max_publish_rate)
                         if self.enabled else 0.0)
        self.keep_history = config.history > 0
        self.lag = 0.0
        self.cycle = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._z: zenoh.Session | None = None              # set by start, cleared by stop
        self._pass_lock = threading.Lock()                # one publication pass at a time
        self._json_gate: zenoh.Publisher | None = None       # <prefix>/**/@estimate/json
        self._json: dict[str, zenoh.Publisher] = {}         # session name -> its publisher
        # session name -> its declared @estimate publisher (MAX_DECLARED, DECLARE_PER_PASS)
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._declarable = 0                  # declarations this pass may still make
        self.json_publications = 0

    def start(self, z: zenoh.Session) -> None:
        if not self.enabled:
            return
        self._json_gate = z.declare_publisher(
            wire.channel_key(self.registry.prefix, "**", "estimate/json"))
        self._z = z
        self._thread = threading.Thread(target=self._loop, args=(z,), name="frischd-publish",
                                        daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout)
            self._thread = None
        with self._pass_lock:
            self._z = None                      # publish_changed is a no-op from here
        self._close_json()
        self._prune(set())
        if self._json_gate is not None:
            gate, self._json_gate = self._json_gate, None
            try:
                gate.undeclare()
            except Exception:
                pass

    def _close_json(self) -> None:
        pubs, self._json = self._json, {}
        for pub in pubs.values():
            try:
                pub.undeclare()
            except Exception:
                pass

    def _prune(self, names: set[str]) -> None:
        """Undeclare the ``@estimate`` publishers of sessions not in ``names`` (gone)."""
        for name in [n for n in self._pubs if n not in names]:
            try:
                self._pubs.pop(name).undeclare()
            except Exception:
                pass

    def _put(self, z: zenoh.Session, sess_name: str, key: zenoh.KeyExpr,
             payload: zenoh.ZBytes) -> None:
        """``payload`` on ``key``: through the session's declared publisher, declared now if
        the bounds allow (else a session put, the same sample for subscribers)."""
        pub = self._pubs.get(sess_name)
        if pub is None and self._declarable > 0 and len(self._pubs) < MAX_DECLARED:
            self._declarable -= 1
            pub = self._pubs[sess_name] = z.declare_publisher(key, encoding=MSGPACK)
        if pub is not None:
            pub.put(payload)
        else:
            z.put(key, payload, encoding=MSGPACK)

    def _json_publisher(self, z: zenoh.Session, sess_name: str, key: zenoh.KeyExpr
                        ) -> zenoh.Publisher:
        pub = self._json.get(sess_name)
        if pub is None:
            pub = self._json[sess_name] = z.declare_publisher(
                f"{key}/json", encoding=JSON)
        return pub

    def _publish(self, z: zenoh.Session, sess: Session, t0: float, json_wanted: bool) -> float:
        """Publish one session's estimate; returns its update -> publication lag."""
        reg = self.registry
        sess.last_publish = t0
        try:
            tag = sess.tag()
            body = estimate_body(sess, self.daemon_id)
            sess.published_version = body["estimate"]["stream"]["version"]
            if self.keep_history:
                with sess.lock:
                    sess.history.append({"time": body["time"],
                                         "estimate": without_stream(body["estimate"])})
            payload = cache_reply(sess, tag, wire.encode(body))
            key = reg.keyexpr(sess, "estimate")
            self._put(z, sess.name, key, payload)
            reg.counters["publications"] += 1
            if json_wanted:
                jpub = self._json_publisher(z, sess.name, key)
                if jpub.matching_status.matching:
                    jpub.put(wire.encode_json(body))
                    self.json_publications += 1
            if sess.last_update > 0:
                return body["time"] - sess.last_update
        except Exception as exc:
            reg.count_error("internal")
            logs.log("publish_failed", "error", limit_key=(sess.name,),
                     session=sess.name, code="internal", message=repr(exc))
        return 0.0

    def publish_changed(self, sessions: Sequence[Session]) -> None:
        """Publish those of ``sessions`` that are due, now (within the ingest worker's pass).

        Due: changed since their last publication, and last published at least
        ``publish_interval`` ago (and ``10 x`` their solve time). Only sessions
        whose estimate is known to be cheap (timed under ``SLOW_ESTIMATE``, or of
        a kind with a batched solve) are published here; the others wait for
        the publisher's own thread, so that no slow solve stalls ingest. The samples
        just applied reach the monitors without waiting for the publisher's
        own period, and the same solve leaves the reply that exact queries
        read (``sess.reply_cache``). A no-op until :meth:`start` and after
        :meth:`stop`; one pass at a time with the publisher's own loop.
        """
        if self._z is None or not sessions:
            return
        # only estimates known to be cheap: a slow solve (up to its 1 s budget) or one
        # not yet timed of a kind without a batched solve would stall ingest for all
        # sessions; the publisher's own thread publishes those
        cheap = [s for s in sessions if s.estimate_cost < SLOW_ESTIMATE
                 and (s.estimate_cost > 0.0 or batched(type(s.estimator)))]
        if not cheap:
            return
        with self._pass_lock:
            z = self._z
            if z is not None:
                self._pass(z, cheap)

    def _pass(self, z: zenoh.Session, sessions: Sequence[Session]) -> float:
        """One publication pass over the due ones of ``sessions``; returns its CPU seconds."""
        gate = self._json_gate
        json_wanted = gate is not None and gate.matching_status.matching
        if self._json and not json_wanted:
            self._close_json()              # nobody listens
        t0 = time.time()
        c0 = time.thread_time()
        interval = self.interval
        due = [s for s in sessions if s.version != s.published_version
               # at most every publish_interval; a kind whose estimate is expensive is
               # published less often: its solve takes at most ~10% of the time between
               # its publications
               and t0 - s.last_publish >= max(interval, 10 * s.estimate_cost)]
        if not due:
            return time.thread_time() - c0
        lag = 0.0
        self._declarable = DECLARE_PER_PASS
        last_yield = time.perf_counter()
        pause = self.handoff.pause            # a query in flight: let it take the GIL

        def between() -> None:
            nonlocal last_yield
            last_yield = pause(last_yield, YIELD_EVERY)

        reg = self.registry
        for chunk in pass_chunks(due):
            if self._stop.is_set():
                break
            between()
            if len(chunk) > 1:
                try:
                    prime(chunk, between)   # one batched solve; the puts below are lookups
                except Exception as exc:
                    reg.count_error("internal")
                    logs.log("prime_failed", "error", code="internal", message=repr(exc))
            for sess in chunk:
                between()
                lag = max(lag, self._publish(z, sess, t0, json_wanted))
        self.lag = lag
        self.cycle = time.time() - t0
        return time.thread_time() - c0

    def _loop(self, z: zenoh.Session) -> None:
        """Sessions that no ingest pass published (throttled, or changed another way)."""
        reg = self.registry
        interval = self.interval
        wait = interval / LOOP_SPLIT
        stop = self._stop
        loops = 0
        while not stop.wait(wait):
            sessions = reg.sessions()
            with self._pass_lock:
                if len(self._json) > len(sessions):
                    self._close_json()          # sessions went away
                loops += 1
                if len(self._pubs) > len(sessions) or not loops % PRUNE_EVERY:
                    self._prune({s.name for s in sessions})     # deleted sessions' publishers
                cpu = self._pass(z, sessions)
            # budget: this loop's passes take at most PUBLISH_SHARE of the daemon's time.
            # The pass's CPU time counts, not its wall time: under ingest a pass's wall
            # time includes waiting for the GIL.
            wait = max(interval / LOOP_SPLIT, cpu * (1 - PUBLISH_SHARE) / PUBLISH_SHARE)
