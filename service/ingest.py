"""The samples hot path: zenoh's FIFO channel -> one worker applying batches.

The daemon's wildcard samples subscriber hands every sample to a bounded
zenoh ``FifoChannel`` in Rust, so receiving a sample never needs the GIL
(a Python callback per sample did: at 50k messages/s its thread fought the
worker and the queryables for the interpreter). One worker thread pulls the
channel in bulk with ``try_recv``. When the channel is full, zenoh's
reception waits, which back-pressures ``BLOCK`` publishers through TCP:
nothing is dropped, and memory is bounded by ``max_channel_messages``
samples in the channel plus ``max_pending_bytes`` in the worker's pass.

For every session the worker checks each message (schema, width, sequence
numbers) on its own, then joins the rows of that session's valid messages
into one array and makes one ``estimator.update`` call. numpy's per-call
overhead (a few µs) is paid once per group, not once per message.

Every kind gives the same estimate for any split of a stream into batches
(the conformance suite checks it), so grouping does not change results beyond
rounding. When a group is rejected (a NaN in one message, say), the worker
applies its messages one by one, so only the bad message is refused. Order
within a session is kept, because there is only one worker.
"""

from __future__ import annotations

import collections
import threading
import time
import traceback
from typing import TYPE_CHECKING, Any

import msgpack
import numpy as np

from frisch import estimators, wire

from . import logs

if TYPE_CHECKING:
    from .daemon import Daemon
    from .session import Session

MAX_DRAIN = 20_000          # messages taken per pass: bounds the latency of a pass
SMALL_PASS = 1000           # fewer queued than this: wait (up to MAX_WAIT) for more
MAX_WAIT = 0.005            # seconds a pass may be delayed to gather a bigger batch
YIELD_EVERY = 0.0001        # seconds of work in a pass between GIL yields (query latency)
MAX_GROUP_ROWS = 200_000    # rows joined into one update


class Message:
    __slots__ = ("rows", "raw", "r", "c", "pub", "seq", "size")

    def __init__(self, rows: np.ndarray | None, raw: bytes | None, r: int, c: int,
                 pub: str | None, seq: int | None, size: int) -> None:
        self.rows, self.raw, self.r, self.c, self.pub, self.seq = rows, raw, r, c, pub, seq
        self.size = size


def parse(payload: bytes, max_rows: int, max_cols: int) -> Message:
    """Schema checks of one samples message, without touching numpy for raw data."""
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as exc:
        raise wire.WireError("bad_payload", f"not valid msgpack: {exc}") from None
    # fast path: the raw form as the clients send it, every field well-formed
    if type(msg) is dict and len(msg) == 5:
        data = msg.get("data")
        shape = msg.get("shape")
        pub = msg.get("pub")
        seq = msg.get("seq")
        if (type(data) is bytes and type(shape) is list and len(shape) == 2
                and type(pub) is str and type(seq) is int and seq >= 0 and msg.get("v") == 1):
            r, c = shape
            if (type(r) is int and type(c) is int and 0 <= r <= max_rows and 0 <= c <= max_cols
                    and len(data) == 8 * r * c):
                return Message(None, data, r, c, pub, seq, len(payload))
    if type(msg) is not dict:
        raise wire.WireError("bad_payload", "samples message must be a map")
    if msg.get("v", 1) != wire.VERSION:
        raise wire.WireError("bad_version", f"unsupported schema version {msg.get('v')!r}")
    pub = msg.get("pub")
    seq = msg.get("seq")
    if pub is not None and type(pub) is not str:
        raise wire.WireError("bad_payload", "pub must be a string")
    if seq is not None and (type(seq) is not int or seq < 0):
        raise wire.WireError("bad_payload", "seq must be a non-negative integer")
    data = msg.get("data")
    if data is not None:
        shape = msg.get("shape")
        if (type(shape) is not list or len(shape) != 2 or type(shape[0]) is not int
                or type(shape[1]) is not int or shape[0] < 0 or shape[1] < 0):
            raise wire.WireError("bad_shape", "shape must be [rows, cols] of non-negative integers")
        if type(data) is not bytes:
            raise wire.WireError("bad_payload", "data must be bytes")
        r, c = shape
        if r > max_rows:
            raise wire.WireError("too_many_rows", f"{r} rows in one message exceeds {max_rows}")
        if c > max_cols:
            raise wire.WireError("bad_shape", f"{c} columns exceeds {max_cols}")
        if len(data) != 8 * r * c:
            raise wire.WireError("bad_shape", f"{len(data)} bytes do not hold a {r}x{c} "
                                              "float64 array")
        return Message(None, data, r, c, pub, seq, len(payload))
    # the slower, hand-written form (lists of lists)
    rows, pub, seq = wire.decode_samples(payload, max_rows=max_rows, max_cols=max_cols)
    return Message(rows, None, rows.shape[0], rows.shape[1], pub, seq, len(payload))


class IngestWorker:
    """One thread applying queued sample messages to their sessions."""

    def __init__(self, daemon: Daemon) -> None:
        self.daemon = daemon
        self.queue: collections.deque = collections.deque()
        self._wake = threading.Event()   # set by stop()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="frischd-ingest", daemon=True)
        self.passes = 0
        self.busy_seconds = 0.0
        # written by one thread each, so their difference needs no lock
        self.bytes_in = 0            # payload bytes taken from the channel
        self.bytes_out = 0           # payload bytes processed
        self.waits = 0               # passes that left samples waiting (back-pressure)
        self.max_pending_bytes = daemon.cfg.limits.max_pending_bytes
        self._source: Any = None     # the samples subscriber's channel (zenoh Handler)
        self._carry: tuple[str, bytes] | None = None   # pulled, kept for the next pass

    def attach(self, handler: Any) -> None:
        """Pull samples from ``handler`` (a zenoh ``FifoChannel`` handler) from now on."""
        self._source = handler

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=timeout)

    def pending(self) -> int:
        return len(self.queue) + (self._carry is not None)

    def _pull(self) -> bool:
        """Move samples from zenoh's channel into the queue, within one pass's bounds.

        A pass takes at most ``MAX_DRAIN`` messages and ``max_pending_bytes``
        of payload (always at least one message). A sample pulled past a bound
        is carried to the next pass and counted in ``waits``. Returns True when
        a bound was hit (more is waiting).
        """
        src = self._source
        q = self.queue
        room = MAX_DRAIN - len(q)
        budget = self.max_pending_bytes - (self.bytes_in - self.bytes_out)
        taken = 0
        item = self._carry
        self._carry = None
        full = False
        last_yield = time.perf_counter()
        while True:
            if not room & 127:
                now = time.perf_counter()
                if now - last_yield > YIELD_EVERY:
                    time.sleep(0)        # let a waiting query thread take the GIL
                    last_yield = now
            if item is None:
                if src is None:
                    break
                try:
                    sample = src.try_recv()
                except Exception:                 # undeclared and drained: closed
                    self._source = src = None
                    break
                if sample is None:
                    break
                item = (str(sample.key_expr), sample.payload.to_bytes())
            size = len(item[1])
            if room <= 0 or (taken + size > budget and (q or taken)):
                self._carry = item
                self.waits += 1
                full = True
                break
            q.append(item)
            taken += size
            room -= 1
            item = None
        self.bytes_in += taken
        return full

    def _run(self) -> None:
        q = self.queue
        while True:
            full = self._pull()
            if len(q) < SMALL_PASS and not full and not self._stop.is_set():
                # Light load: let samples gather in zenoh's channel for up to MAX_WAIT
                # (bigger groups per session, one update each; 200 wake-ups a second
                # at most, so an idle worker barely touches the GIL).
                self._wake.wait(MAX_WAIT)
                full = self._pull()
            if not q:
                if self._stop.is_set():
                    return    # the daemon undeclared the subscriber first: channel drained
                continue
            n = min(len(q), MAX_DRAIN)
            batch = [q.popleft() for _ in range(n)]
            t0 = time.perf_counter()
            try:
                self.process(batch)
            except Exception as exc:   # never let the worker die
                self.daemon._count_error("internal")
                logs.log("internal_error", "error", code="internal", message=repr(exc),
                         trace=traceback.format_exc(limit=4))
            self.busy_seconds += time.perf_counter() - t0
            self.passes += 1
            self.bytes_out += sum(len(p) for _, p in batch)

    # ------------------------------------------------------------------ work
    def process(self, batch: list[tuple[str, bytes]]) -> None:
        d = self.daemon
        lim = d.cfg.limits
        by_key = d._by_samples_key
        groups: dict[Session, list[Message]] = {}
        counters = d.counters
        counters["messages"] += len(batch)
        last_yield = time.perf_counter()
        for i, (key, payload) in enumerate(batch):
            if not i & 127:
                now = time.perf_counter()
                if now - last_yield > YIELD_EVERY:
                    time.sleep(0)      # let a waiting query thread take the GIL
                    last_yield = now
            sess = by_key.get(key)
            if sess is None:
                d.unknown_samples(key)
                continue
            try:
                if len(payload) > lim.max_payload_bytes:
                    raise wire.WireError("too_large", f"payload of {len(payload)} bytes exceeds "
                                                      f"max_payload_bytes={lim.max_payload_bytes}")
                m = parse(payload, lim.max_rows_per_message, lim.max_width)
            except wire.WireError as exc:
                sess.count_error(exc.code)
                d._count_error(exc.code)
                logs.log("bad_samples", "warn", limit_key=(sess.name, exc.code),
                         session=sess.name, code=exc.code, message=exc.message)
                continue
            group = groups.get(sess)
            if group is None:
                groups[sess] = [m]
            else:
                group.append(m)
        for sess, msgs in groups.items():
            now = time.perf_counter()
            if now - last_yield > YIELD_EVERY:
                time.sleep(0)          # let a waiting query thread take the GIL
                last_yield = now
            accepted, failures = apply_group(sess, msgs)
            counters["samples"] += accepted
            for code, count, rows in failures:
                d._count_error(code, count)
                logs.log("bad_samples", "warn", limit_key=(sess.name, code), session=sess.name,
                         code=code, rows=rows, messages=count)


def apply_group(sess: Session, msgs: list[Message]) -> tuple[int, list[tuple[str, int, int]]]:
    """Apply one session's messages in order. -> (accepted rows, [(code, messages, rows)])."""
    width = sess.estimator.width
    failures: dict[str, list[int]] = {}
    with sess.lock:
        st = sess.stream
        st["messages"] += len(msgs)
        parts: list[Message] = []
        for m in msgs:
            skip = sess.position(m.pub, m.seq, m.r)
            if skip is None:
                continue                          # a replay: counted as duplicates
            if m.c != width or m.r == 0:
                code = "empty_batch" if m.r == 0 else "bad_width"
                st["rejected"] += m.r - skip
                sess.record_error(code)
                f = failures.setdefault(code, [0, 0])
                f[0] += 1
                f[1] += m.r - skip
                continue
            if skip:
                m = _tail(m, skip)
            parts.append(m)
        if not parts:
            return 0, [(c, v[0], v[1]) for c, v in failures.items()]
        accepted = 0
        if len(parts) == 1 or sum(p.r for p in parts) > MAX_GROUP_ROWS:
            chunks = [[p] for p in parts] if len(parts) > 1 else [parts]
        else:
            chunks = [parts]
        for chunk in chunks:
            try:
                rows = _join(chunk, width)
                sess.estimator.update(rows)
                accepted += rows.shape[0]
            except Exception as exc:
                if len(chunk) == 1:
                    _reject(sess, chunk[0], _code(sess, exc), failures)
                    continue
                for p in chunk:                  # find the bad message(s)
                    try:
                        sess.estimator.update(_join([p], width))
                        accepted += p.r
                    except Exception as exc1:
                        _reject(sess, p, _code(sess, exc1), failures)
        if accepted:
            st["samples"] += accepted
            sess.version += 1
            sess.last_update = time.time()
    return accepted, [(c, v[0], v[1]) for c, v in failures.items()]


def _code(sess: Session, exc: Exception) -> str:
    """An estimator's refusal keeps its code; anything else is a bug, logged with a trace."""
    if isinstance(exc, estimators.EstimatorError):
        return exc.code
    logs.log("internal_error", "error", session=sess.name, code="internal", message=repr(exc),
             trace=traceback.format_exc(limit=4))
    return "internal"


def _reject(sess: Session, m: Message, code: str, failures: dict[str, list[int]]) -> None:
    sess.stream["rejected"] += m.r
    sess.record_error(code)
    f = failures.setdefault(code, [0, 0])
    f[0] += 1
    f[1] += m.r


def _tail(m: Message, skip: int) -> Message:
    if m.raw is not None:
        return Message(None, m.raw[8 * skip * m.c:], m.r - skip, m.c, m.pub, m.seq, m.size)
    assert m.rows is not None
    return Message(m.rows[skip:], None, m.r - skip, m.c, m.pub, m.seq, m.size)


def _join(parts: list[Message], width: int) -> np.ndarray:
    if all(p.raw is not None for p in parts):
        # a bytearray copy: estimators get a writable array that owns its memory
        raw = bytearray().join(p.raw for p in parts)  # type: ignore[misc]
        return np.frombuffer(raw, dtype="<f8").reshape(-1, width)
    arrs: list[Any] = [p.rows if p.rows is not None else
                       np.frombuffer(p.raw, dtype="<f8").reshape(-1, width) for p in parts]
    return arrs[0] if len(arrs) == 1 else np.concatenate(arrs)
