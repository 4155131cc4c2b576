"""The samples hot path: zenoh's FIFO channels -> one worker applying batches.

The samples subscribers hand every sample to a bounded zenoh ``FifoChannel``
in Rust, so receiving one never needs the GIL. One worker thread pulls the
channels in bulk with ``try_recv``. When a channel is full, zenoh's reception
waits, which back-pressures ``BLOCK`` publishers through TCP: nothing is
dropped, and memory is bounded by ``max_channel_messages`` samples in the
channel plus ``max_pending_bytes`` in the worker's pass.

A pass groups its messages by key, checks and decodes them (one block per
publisher's run in the clients' layout, :mod:`.batches`) and makes one update
per session (stacked across sessions where the kind has ``update_many``).
Every kind gives the same estimate for any split of a stream (the conformance
suite checks it), so grouping changes nothing beyond rounding; a rejected
group is applied message by message, so only the bad one is refused. Order
within a session is kept, because there is only one worker.
"""

from __future__ import annotations

import collections
import threading
import time
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import zenoh

from frisch import wire

from . import logs
from .batches import STACK, apply_groups, check_messages
from .config import Limits
from .handoff import Handoff
from .registry import Registry
from .sources import SourcePayload, source_samples

if TYPE_CHECKING:
    from .session import Session

MAX_DRAIN = 20_000          # messages taken per pass: bounds the latency of a pass
SMALL_PASS = 1000           # fewer queued than this: wait (up to MAX_WAIT) for more
MAX_WAIT = 0.005            # seconds a pass may be delayed to gather a bigger batch
YIELD_EVERY = 0.0001        # seconds of work in a pass between GIL yields (query latency)
#: a pass hands the sessions it updated to ``after_pass`` (the publications) every this
#: many, not once at its end: at most this many sessions wait with new samples and no
#: solved estimate (an exact query of many sessions solves those itself), and the first
#: sessions of a long pass are published without waiting for the rest
PUBLISH_EVERY = 64
SOURCE_SHARE = 1000         # source messages a pass may take beyond a full @samples share
SOURCE_SHARE_BYTES = 1 << 20
_MAP_FIRST = wire.MSGPACK_MAP_FIRST_BYTES


class TextPayload(bytes):
    """A samples payload that does not open a msgpack map, with its zenoh encoding.

    Only such payloads have their ``sample.encoding`` read (JSON and CSV
    samples); the msgpack fast path queues plain ``bytes``.
    """

    encoding: str | None = None


class IngestWorker:
    """One thread applying queued sample messages to the sessions of ``registry``.

    ``start(z)`` declares the wildcard samples subscriber on ``z`` and starts
    the thread; ``stop()`` undeclares it first, then applies what is queued.
    ``process(batch)`` is one pass over ``(key, payload)`` pairs (no network).
    """

    def __init__(self, registry: Registry, limits: Limits,
                 observe_pass: Callable[[float], None] | None = None,
                 after_pass: Callable[[list[Session]], None] | None = None,
                 stack: int = STACK, handoff: Handoff | None = None) -> None:
        self.registry = registry
        self.handoff = handoff if handoff is not None else Handoff()   # when to yield the GIL
        self.limits = limits
        self.stack = stack                   # sessions per update_many call (stacked_updates)
        self.observe_pass = observe_pass     # told each pass's seconds (latency histogram)
        self.after_pass = after_pass         # told the sessions a pass updated (publications),
        #                                      PUBLISH_EVERY at a time
        self.queue: collections.deque = collections.deque()
        self._wake = threading.Event()   # set by stop()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="frischd-ingest", daemon=True)
        self.passes = 0
        self.busy_seconds = 0.0
        # written by one thread each, so their difference needs no lock
        self.bytes_in = 0            # payload bytes taken from the channel
        self.bytes_out = 0           # payload bytes processed
        self._queued_bytes = 0       # payload bytes in ``queue`` (no sum over a pass)
        self.waits = 0               # passes that left samples waiting (back-pressure)
        self.run_messages = 0        # messages decoded as runs (wire.parse_samples_run)
        self._yielded = 0.0           # perf_counter of the last yield to queries (_yield)
        self.max_pending_bytes = limits.max_pending_bytes
        self._subscribers: list[Any] = []
        self._sources: list[Any] = []   # the samples subscribers' channels (zenoh Handlers)
        self._carry: tuple[zenoh.KeyExpr, bytes] | None = None   # pulled, kept for the next pass

    def start(self, z: zenoh.Session) -> None:
        """Subscribe to the samples of the names this daemon owns and start the thread.

        One subscriber per ``owns`` pattern (``<prefix>/<pattern>/@samples``;
        ``<prefix>/**/@samples`` for the default ``**``), so a shard never
        receives the samples of another shard's names
        (:meth:`Registry.samples_keys`). Samples go into a bounded channel in
        Rust (no GIL per sample); the worker pulls them in bulk.
        """
        for key in self.registry.samples_keys():
            sub = z.declare_subscriber(
                key, zenoh.handlers.FifoChannel(self.limits.max_channel_messages))
            self._subscribers.append(sub)
            self._sources.append(sub.handler)
        self.registry.sources.start(z)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """No new samples, then apply what is queued (so a final snapshot holds every row)."""
        subs, self._subscribers = self._subscribers, []
        for sub in subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        self.registry.sources.stop()
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout)

    def pending(self) -> int:
        return len(self.queue) + (self._carry is not None)

    def status(self) -> dict[str, Any]:
        """The ``ingest`` part of the daemon's status reply."""
        return {"ingest": {"pending_messages": self.pending(),
                           "pending_bytes": self.bytes_in - self.bytes_out,
                           "backpressure_waits": self.waits, "passes": self.passes,
                           "run_messages": self.run_messages,
                           "busy_seconds": round(self.busy_seconds, 6),
                           "sources": self.registry.sources.status()}}

    def _pull(self) -> bool:
        """Move samples from zenoh's channels into the queue, within one pass's bounds.

        The channels (one per ``owns`` pattern) are drained in turn, each pass
        starting with the next one, so a busy one cannot starve another. A pass
        takes at most ``MAX_DRAIN`` messages and ``max_pending_bytes``
        of payload (always at least one message). A sample pulled past a bound
        is carried to the next pass and counted in ``waits``. Returns True when
        a bound was hit (more is waiting).

        A queued key is the sample's ``zenoh.KeyExpr`` (it hashes and compares as
        its string): :meth:`process` makes the ``str`` once per key of a pass.
        """
        sources = self._sources
        q = self.queue
        append = q.append
        map_first = _MAP_FIRST
        pause = self.handoff.pause
        room = MAX_DRAIN - len(q)
        budget = self.max_pending_bytes - (self.bytes_in - self.bytes_out)
        taken = 0
        full = False
        last_yield = time.perf_counter()
        item, self._carry = self._carry, None
        if item is not None:          # pulled past a bound last pass: it comes first
            if room <= 0 or (len(item[1]) > budget and q):
                self._carry, full = item, True
                self.waits += 1
            else:
                append(item)
                taken, room = len(item[1]), room - 1
        at = 0                     # the source being drained; the next when it is empty
        while not full and at < len(sources):
            try_recv = sources[at].try_recv
            at += 1
            while True:
                if not room & 31:
                    last_yield = pause(last_yield, YIELD_EVERY)  # a query: run or answer it
                try:
                    sample = try_recv()
                except Exception:                 # undeclared and drained: closed
                    at -= 1
                    del sources[at]
                    break
                if sample is None:
                    break
                data = sample.payload.to_bytes()
                size = len(data)
                if data and data[0] in map_first:    # msgpack: the encoding is never read
                    item = (sample.key_expr, data)
                else:                             # not msgpack: JSON or CSV text?
                    text = TextPayload(data)
                    text.encoding = str(sample.encoding)
                    item = (sample.key_expr, text)
                if room <= 0 or (taken + size > budget and (q or taken)):
                    self._carry = item
                    self.waits += 1
                    full = True
                    break
                append(item)
                taken += size
                room -= 1
        if len(sources) > 1:
            sources.append(sources.pop(0))   # the next pass starts with another: none starves
        self.bytes_in += taken
        self._queued_bytes += taken
        if self.registry.sources.channels:
            # every pass takes some source messages, even when @samples filled it
            full = self._pull_sources(max(room, SOURCE_SHARE),
                                      max(budget - taken, SOURCE_SHARE_BYTES)) or full
        return full

    def _pull_sources(self, room: int, budget: int) -> bool:
        """Messages of the source subscribers (:mod:`.sources`), within the same bounds."""
        q = self.queue
        taken = 0
        full = False
        for src in self.registry.sources.channels:
            handler = src.handler
            while True:
                if room <= 0 or taken >= budget:
                    self.waits += 1
                    full = True
                    break
                try:
                    sample = handler.try_recv()
                except Exception:                 # undeclared and drained
                    break
                if sample is None:
                    break
                data = SourcePayload(sample.payload.to_bytes())
                data.source = src
                q.append((src.keyexpr, data))
                taken += len(data)
                room -= 1
            if full:
                break
        self.bytes_in += taken
        self._queued_bytes += taken
        return full

    def _run(self) -> None:
        q = self.queue
        while True:
            full = self._pull()
            if len(q) < SMALL_PASS and not full and not self._stop.is_set():
                # Light load: let samples gather in zenoh's channel for up to MAX_WAIT
                # (bigger groups per session, one update each; 200 wake-ups a second
                # at most, so an idle worker barely touches the GIL).
                self.handoff.idle(self._wake, MAX_WAIT)   # queries are answered meanwhile
                full = self._pull()
            if not q:
                if self._stop.is_set():
                    return    # the daemon undeclared the subscriber first: channel drained
                continue
            if len(q) <= MAX_DRAIN:                  # the usual case: the whole queue
                batch = list(q)
                q.clear()
                size, self._queued_bytes = self._queued_bytes, 0
            else:
                batch = [q.popleft() for _ in range(MAX_DRAIN)]
                size = sum(len(p) for _, p in batch)
                self._queued_bytes -= size
            t0 = time.perf_counter()
            try:
                self.process(batch)
            except Exception as exc:   # never let the worker die
                self.registry.count_error("internal")
                logs.log("internal_error", "error", code="internal", message=repr(exc),
                         trace=traceback.format_exc(limit=4))
            took = time.perf_counter() - t0
            self.busy_seconds += took
            self.passes += 1
            if self.observe_pass is not None:
                self.observe_pass(took)
            self.bytes_out += size

    # ------------------------------------------------------------------ work
    def process(self, batch: list[tuple[str | zenoh.KeyExpr, bytes]]) -> None:
        """One pass: ``batch`` grouped by key (order kept per key), then one update per session.

        A key's messages that are one publisher's consecutive run in the
        clients' exact layout are decoded together (:func:`frisch.wire.parse_samples_run`);
        any other message is parsed on its own, as before.
        """
        reg = self.registry
        lookup = reg.by_samples_key
        groups: dict[Session, list[wire.Samples]] = {}
        reg.counters["messages"] += len(batch)
        by_key: dict[str | zenoh.KeyExpr, list[bytes]] = {}
        from_sources: list[SourcePayload] = []
        source_type = SourcePayload
        pause = self._yield
        for i, (key, payload) in enumerate(batch):
            if not i & 1023:
                pause()                       # a query: answer it (a pass can be 20 000)
            if type(payload) is source_type:
                from_sources.append(payload)      # type: ignore[arg-type]
                continue
            same = by_key.get(key)
            if same is None:
                by_key[key] = [payload]
            else:
                same.append(payload)
        self._yielded = time.perf_counter()
        for keyexpr, payloads in by_key.items():
            self._yield()
            key = str(keyexpr)                # once per key: _pull queues zenoh's KeyExpr
            sess = lookup(key)
            if sess is None:
                self._unknown(key, len(payloads))
                continue
            group = groups.get(sess)
            if group is None:
                group = groups[sess] = []
            self._parse(sess, payloads, group)
        for payload in from_sources:
            self._from_source(payload, groups)
        counters = reg.counters
        count_error = reg.count_error
        items = list(groups.items())
        for start in range(0, len(items), PUBLISH_EVERY):
            updated: list[Session] = []
            part = dict(items[start:start + PUBLISH_EVERY])
            for sess, accepted, failures in apply_groups(part, self._yield, self.stack,
                                                         reg.journal.note):
                counters["samples"] += accepted
                if accepted:
                    updated.append(sess)
                for code, count, rows in failures:
                    count_error(code, count)
                    logs.log("bad_samples", "warn", limit_key=(sess.name, code),
                             session=sess.name, code=code, rows=rows, messages=count)
            if updated and self.after_pass is not None:
                self.after_pass(updated)

    def _yield(self) -> None:
        """Let a query handler in flight take the GIL, at most every ``YIELD_EVERY`` seconds
        (:class:`.Handoff`: no yield, and none of its cost, while no query runs)."""
        self._yielded = self.handoff.pause(self._yielded, YIELD_EVERY)

    def _parse(self, sess: Session, payloads: list[bytes], group: list[wire.Samples]) -> None:
        """``payloads`` of one session's key, checked into ``group`` (:func:`.check_messages`)."""
        def bad(exc: wire.WireError) -> None:
            self._bad(sess, exc)

        self.run_messages += check_messages(payloads, sess.estimator.width, self.limits, group,
                                            bad)

    def _bad(self, sess: Session, exc: wire.WireError) -> None:
        """A bad message for ``sess``: counted (session and daemon) and logged."""
        sess.count_error(exc.code)
        self.registry.count_error(exc.code)
        logs.log("bad_samples", "warn", limit_key=(sess.name, exc.code),
                 session=sess.name, code=exc.code, message=exc.message)

    def _from_source(self, payload: SourcePayload, groups: dict[Session, list[wire.Samples]]
                     ) -> None:
        """One message of a source subscriber: rows for each session it feeds."""
        lim = self.limits
        reg = self.registry
        if len(payload) > lim.max_payload_bytes:
            err: wire.WireError | None = wire.WireError(
                "too_large", f"payload of {len(payload)} bytes exceeds "
                             f"max_payload_bytes={lim.max_payload_bytes}")
        else:
            err = None
        for name in payload.source.names:
            sess = reg.get(name)
            if sess is None or not sess.source:
                continue
            try:
                if err is not None:
                    raise err
                m = source_samples(payload, sess.source["source_format"],
                                   sess.estimator.width, lim)
            except wire.WireError as exc:
                self._bad(sess, exc)
                continue
            groups.setdefault(sess, []).append(m)

    def _unknown(self, key: str, count: int = 1) -> None:
        """``count`` samples messages for a name with no session.

        Errors if we own the name; else not ours (and not counted as messages).
        """
        reg = self.registry
        found = wire.split_channel_key(reg.prefix, key)
        name = found[0] if found else key
        if found is None or not reg.owns(name):
            reg.counters["messages"] -= count
            return
        reg.count_error("unknown_session", count)
        logs.log("bad_samples", "warn", limit_key=(name, "unknown_session"),
                 session=name, code="unknown_session", message="no such session")
