"""One named estimator session: the estimator, its stream bookkeeping, a lock.

Every mutation and every read of the estimator happens under ``lock``; the
zenoh callbacks that call in here run on their own threads.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from frisch import estimators, wire

if TYPE_CHECKING:
    from .replies import CachedReply

SLOW_ESTIMATE = 0.005   # seconds: slower estimates are solved outside the session lock
SOLVE_BUDGET = 1.0      # seconds: a solve beyond it is flagged ``solve_budget`` ...
BUDGET_SPACING = 10.0   # ... and not repeated before BUDGET_SPACING times its cost has passed
MAX_PUB_BYTES = 256     # a publisher id longer than this (UTF-8) is refused (``bad_pub``)
# ``missing`` adds gaps of up to 2**53 rows (the wire's seq bound) over any number of
# publishers: it saturates here, so no reply or snapshot holds an integer msgpack cannot
# encode (one hostile seq once made every snapshot of the daemon fail)
MAX_MISSING = 2**53
HISTORY_BYTES = 4 * 1024 * 1024   # encoded bytes of published estimates a session keeps
PUB_ENTRY_BYTES = 64    # what one publisher table entry costs beyond its id


class BytePool:
    """Bytes that many history rings share under one daemon-wide limit.

    ``limit`` is ``max_total_state_bytes``; ``elsewhere()`` the bytes counted
    against it otherwise (the sessions' estimator state), so state and history
    together stay within the limit.
    """

    __slots__ = ("limit", "elsewhere", "used", "_lock")

    def __init__(self, limit: int, elsewhere: Any = lambda: 0) -> None:
        self.limit = limit
        self.elsewhere = elsewhere
        self.used = 0
        self._lock = threading.Lock()

    def take(self, n: int) -> bool:
        with self._lock:
            if self.used + n + self.elsewhere() > self.limit:
                return False
            self.used += n
            return True

    def give(self, n: int) -> None:
        with self._lock:
            self.used -= n


class HistoryRing:
    """The last published estimates, bounded by count and by encoded bytes.

    Entries are kept msgpack-encoded (``frisch.wire``): about 9 bytes per number
    instead of ~32 as Python objects, and a byte count that is exact. The oldest
    entries go first when either bound is hit; an entry larger than the byte
    bound is not kept. Iterating decodes.
    """

    __slots__ = ("_items", "maxlen", "max_bytes", "nbytes", "pool")

    def __init__(self, maxlen: int, max_bytes: int = HISTORY_BYTES,
                 pool: BytePool | None = None) -> None:
        self._items: collections.deque[bytes] = collections.deque()
        self.maxlen = max(int(maxlen), 1)
        self.max_bytes = max(int(max_bytes), 0)
        self.nbytes = 0
        self.pool = pool

    def bound(self, max_bytes: int, pool: BytePool | None = None) -> None:
        """Tighten the byte bound (the session's share of ``max_state_bytes``) and
        count the entries in ``pool`` (``max_total_state_bytes``); call before use."""
        self.max_bytes = max(min(self.max_bytes, int(max_bytes)), 0)
        self.pool = pool

    def append(self, entry: dict[str, Any]) -> None:
        data = wire.encode(entry)
        n = len(data)
        items = self._items
        if n > self.max_bytes:
            return
        while items and (len(items) >= self.maxlen or self.nbytes + n > self.max_bytes):
            self._drop()
        pool = self.pool
        while pool is not None and not pool.take(n):
            if not items:
                return                  # the daemon-wide limit leaves no room: not kept
            self._drop()
        items.append(data)
        self.nbytes += n

    def _drop(self) -> None:
        n = len(self._items.popleft())
        self.nbytes -= n
        if self.pool is not None:
            self.pool.give(n)

    def clear(self) -> None:
        while self._items:
            self._drop()

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self):
        return (wire.decode(d) for d in list(self._items))

    def last(self, n: int) -> list[dict[str, Any]]:
        """The newest ``n`` entries, oldest first (decodes only those)."""
        items = list(self._items)
        return [wire.decode(d) for d in items[max(len(items) - n, 0):]] if n > 0 else []


@contextlib.contextmanager
def holding_free(sessions: Iterable[Session]) -> Iterator[list[Session]]:
    """The locks of those of ``sessions`` that are free now, taken without waiting;
    yields the others (busy), released after.

    The ingest worker's stacked update holds these through one ``update_many``
    and never waits for a lock while it holds some: a session whose lock a
    query or a publication holds is left out (and updated on its own after,
    its one lock taken as usual), so no thread queues behind a chain of locks
    that are each waiting for the GIL.
    """
    held: list[threading.Lock] = []
    busy: list[Session] = []
    try:
        for sess in sessions:
            if sess.lock.acquire(blocking=False):
                held.append(sess.lock)
            else:
                busy.append(sess)
        yield busy
    finally:
        for lock in reversed(held):
            lock.release()


class Session:
    __slots__ = (
        "name", "kind", "estimator", "lock", "created", "version", "published_version",
        "last_publish", "_cache", "_cache_version", "history", "stream", "publishers",
        "errors", "last_update", "max_publishers", "state_bytes", "estimate_cost",
        "keyexprs", "reply_cache", "solve_after", "source", "on_change",
    )

    def __init__(self, name: str, estimator: estimators.Estimator, *, history: int = 100,
                 max_publishers: int = 64) -> None:
        self.name = name
        self.kind = estimator.kind
        self.estimator = estimator
        self.lock = threading.Lock()
        self.created = time.time()
        self.version = 0               # bumps on every accepted batch / reset
        self.published_version = 0
        self.last_publish = 0.0
        self._cache: dict[str, Any] | None = None
        self._cache_version = -1
        self.history = HistoryRing(history if history else 1)
        # counters in samples (rows) unless named *_messages
        self.stream = {
            "messages": 0, "samples": 0, "missing": 0, "duplicates": 0,
            "rejected": 0, "errors": 0, "resets": 0,
        }
        self.publishers: collections.OrderedDict[str, int] = collections.OrderedDict()
        self.errors: dict[str, int] = {}
        self.last_update = 0.0
        self.max_publishers = max_publishers
        # CPU seconds the last estimate() took (this thread's, not the wall clock: time
        # spent waiting for the GIL or a lock under load is not the solve's cost, and
        # counted as such it throttled the publications of busy sessions)
        self.estimate_cost = 0.0
        self.solve_after = 0.0         # monotonic time before which an over-budget kind waits
        self.keyexprs: dict[str, Any] = {}   # channel -> zenoh.KeyExpr (Registry.keyexpr)
        self.reply_cache: CachedReply | None = None  # the last reply built (replies.py)
        self.state_bytes = 0           # estimator state size at creation (limits)
        self.source: dict[str, str] | None = None  # {source, source_format}: service/sources.py
        #: told ``(name,)`` after each change to what the estimate reply says (the
        #: registry's change journal, :mod:`.journal`); the ingest pass tells it itself
        self.on_change: Callable[[Sequence[str]], None] | None = None

    # ------------------------------------------------------------------ ingest
    def position(self, pub: str | None, seq: int | None, n: int) -> int | None:
        """Sequence bookkeeping for one message of ``n`` rows (call with the lock held).

        Sequence numbers count rows per publisher. A message that starts past the
        expected row counts the gap as ``missing``. Rows already seen count as
        ``duplicates`` and are not applied again (replays, reconnects). Returns
        how many leading rows to skip, or None when the whole message is a
        replay or refused. A message that is later rejected still advances the
        position: its rows did arrive. A message of no rows from an unknown
        publisher creates no entry (so a flood of them cannot evict a real
        publisher's position); a publisher id longer than :data:`MAX_PUB_BYTES`
        is refused (error ``bad_pub``, rows counted as rejected).
        """
        if pub is None or seq is None:
            return 0
        st = self.stream
        pubs = self.publishers
        expected = pubs.get(pub)
        if expected is None:
            if len(pub) > MAX_PUB_BYTES // 4 and len(pub.encode()) > MAX_PUB_BYTES:
                st["rejected"] += n
                self.record_error("bad_pub")
                return None
            if n == 0:                  # carries no rows: no position to keep (and no eviction)
                return 0
            if len(pubs) >= self.max_publishers:
                pubs.popitem(last=False)
            if seq > 0:                 # rows before a publisher's first message were never seen
                st["missing"] = min(st["missing"] + seq, MAX_MISSING)
            expected = seq
        if seq + n <= expected and n > 0:
            st["duplicates"] += n
            return None
        skip = 0
        if seq < expected:
            skip = expected - seq
            st["duplicates"] += skip
        elif seq > expected:
            st["missing"] = min(st["missing"] + seq - expected, MAX_MISSING)
        pubs[pub] = seq + n
        pubs.move_to_end(pub)
        return skip

    def ingest(self, rows: np.ndarray, pub: str | None, seq: int | None) -> tuple[int, str | None]:
        """Apply one batch now. Returns ``(accepted rows, error code or None)``.

        The daemon's hot path goes through :mod:`frisch.service.ingest`, which groups
        messages; this is the one-message form of the same rules.
        """
        n = rows.shape[0]
        with self.lock:
            try:
                self.stream["messages"] += 1
                skip = self.position(pub, seq, n)
                if skip is None:
                    return 0, None
                rows = rows[skip:]
                try:
                    self.estimator.update(rows)
                except estimators.EstimatorError as exc:
                    self.stream["rejected"] += rows.shape[0]
                    self.record_error(exc.code)
                    return 0, exc.code
                self.stream["samples"] += rows.shape[0]
                self.version += 1
                self.last_update = time.time()
                return rows.shape[0], None
            finally:
                self.changed()

    def tag(self) -> tuple[int, int, int]:
        """Changes whenever anything in an estimate reply would (batches, messages, errors)."""
        st = self.stream
        return self.version, st["messages"], st["errors"]

    def record_error(self, code: str) -> None:
        """Count a bad message (call with the lock held)."""
        self.stream["errors"] += 1
        self.errors[code] = self.errors.get(code, 0) + 1

    def count_error(self, code: str) -> None:
        with self.lock:
            self.stream["messages"] += 1
            self.record_error(code)
            self.changed()

    def changed(self) -> None:
        """Tell :attr:`on_change` that the estimate reply changed (after the change)."""
        note = self.on_change
        if note is not None:
            note((self.name,))

    # ------------------------------------------------------------------- reads
    def stream_info(self) -> dict[str, Any]:
        """Counters (call with the lock held)."""
        out: dict[str, Any] = dict(self.stream)
        out["publishers"] = dict(self.publishers)
        out["error_codes"] = dict(self.errors)
        out["version"] = self.version
        out["last_update"] = self.last_update
        return out

    def snapshot_estimate(self) -> dict[str, Any]:
        """Estimate + stream counters, cached per version (call with the lock held)."""
        if self._cache_version != self.version or self._cache is None:
            t0 = time.thread_time()
            self._cache = self.estimator.estimate()
            self.estimate_cost = time.thread_time() - t0
            if self.estimate_cost > SOLVE_BUDGET:
                self.solve_after = time.monotonic() + BUDGET_SPACING * self.estimate_cost
            self._cache_version = self.version
        out = dict(self._cache)
        out["stream"] = self.stream_info()
        return out

    def estimate_is_stale(self) -> bool:
        """Whether samples arrived since the cached estimate (call with the lock held)."""
        return self._cache_version != self.version or self._cache is None

    def store_estimate(self, est: dict[str, Any], cost: float) -> None:
        """Cache ``est``, solved elsewhere for the current version in ``cost`` seconds
        (a batched solve of many sessions; call with the lock held)."""
        self._cache, self._cache_version, self.estimate_cost = est, self.version, cost

    def current_estimate(self) -> dict[str, Any]:
        """A consistent estimate without holding the lock through a slow solve.

        Cheap kinds are solved under the lock. A kind whose last ``estimate()``
        took longer than :data:`SLOW_ESTIMATE` seconds is solved on an exact copy
        (``from_state(state())``, exact by the conformance suite) outside the
        lock, so samples keep flowing meanwhile.

        Solve budget: a solve that took longer than :data:`SOLVE_BUDGET` is not
        repeated before :data:`BUDGET_SPACING` times its cost has passed; until
        then the last estimate is served. Both carry the flag ``solve_budget``
        and ``solve_seconds`` (the measured cost), so one expensive session
        cannot starve the queries and publications of the others.
        """
        with self.lock:
            if self._cache_version == self.version and self._cache is not None:
                return self._budgeted(self.snapshot_estimate())
            if (self._cache is not None and self.estimate_cost > SOLVE_BUDGET
                    and time.monotonic() < self.solve_after):
                out = dict(self._cache)                 # the last good estimate
                out["stream"] = self.stream_info()
                return self._budgeted(out)
            if self.estimate_cost < SLOW_ESTIMATE:
                return self._budgeted(self.snapshot_estimate())
            version = self.version
            clone = type(self.estimator).from_state(self.estimator.state())
            stream = self.stream_info()
        t0 = time.thread_time()
        est = clone.estimate()
        cost = time.thread_time() - t0
        with self.lock:
            self.estimate_cost = cost
            if cost > SOLVE_BUDGET:
                self.solve_after = time.monotonic() + BUDGET_SPACING * cost
            if self._cache_version < version or self._cache is None:
                self._cache, self._cache_version = est, version
        out = dict(est)
        out["stream"] = stream
        return self._budgeted(out)

    def _budgeted(self, out: dict[str, Any]) -> dict[str, Any]:
        """``out`` with the ``solve_budget`` flag when the last solve exceeded the budget."""
        if self.estimate_cost > SOLVE_BUDGET:
            out["flags"] = [*out.get("flags", []), "solve_budget"]
            out["solve_seconds"] = round(self.estimate_cost, 3)
        return out

    def kept_bytes(self) -> int:
        """Every byte this session keeps: estimator state (at creation), publisher
        table, history ring (encoded) and the cached reply."""
        reply = self.reply_cache
        pubs = sum(len(p) + PUB_ENTRY_BYTES for p in list(self.publishers))
        cached = len(reply.payload) + len(reply.entry) if reply is not None else 0
        return self.state_bytes + pubs + self.history.nbytes + cached

    def reset(self) -> None:
        with self.lock:
            self.estimator.reset()
            self.stream["resets"] += 1
            self.version += 1
            self.history.clear()
            self.solve_after = 0.0
            self.changed()
