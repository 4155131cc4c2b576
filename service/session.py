"""One named estimator session: the estimator, its stream bookkeeping, a lock.

Every mutation and every read of the estimator happens under ``lock``; the
zenoh callbacks that call in here run on their own threads.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any

import numpy as np

from frisch import estimators

SLOW_ESTIMATE = 0.005   # seconds: slower estimates are solved outside the session lock


class Session:
    __slots__ = (
        "name", "kind", "estimator", "lock", "created", "version", "published_version",
        "last_publish", "_cache", "_cache_version", "history", "stream", "publishers",
        "errors", "last_update", "max_publishers", "state_bytes", "estimate_cost",
        "keyexprs", "reply_cache", "source",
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
        self.history: collections.deque = collections.deque(maxlen=max(history, 1) if history
                                                            else 1)
        # counters in samples (rows) unless named *_messages
        self.stream = {
            "messages": 0, "samples": 0, "missing": 0, "duplicates": 0,
            "rejected": 0, "errors": 0, "resets": 0,
        }
        self.publishers: collections.OrderedDict[str, int] = collections.OrderedDict()
        self.errors: dict[str, int] = {}
        self.last_update = 0.0
        self.max_publishers = max_publishers
        self.estimate_cost = 0.0       # seconds the last estimate() took
        self.keyexprs: dict[str, Any] = {}   # channel -> zenoh.KeyExpr (Registry.keyexpr)
        self.reply_cache: tuple | None = None  # (stream tag, encoded reply, monotonic built)
        self.state_bytes = 0           # estimator state size at creation (limits)
        self.source: dict[str, str] | None = None  # {source, source_format}: service/sources.py

    # ------------------------------------------------------------------ ingest
    def position(self, pub: str | None, seq: int | None, n: int) -> int | None:
        """Sequence bookkeeping for one message of ``n`` rows (call with the lock held).

        Sequence numbers count rows per publisher. A message that starts past the
        expected row counts the gap as ``missing``. Rows already seen count as
        ``duplicates`` and are not applied again (replays, reconnects). Returns
        how many leading rows to skip, or None when the whole message is a
        replay. A message that is later rejected still advances the position:
        its rows did arrive.
        """
        if pub is None or seq is None:
            return 0
        st = self.stream
        pubs = self.publishers
        expected = pubs.get(pub)
        if expected is None:
            if len(pubs) >= self.max_publishers:
                pubs.popitem(last=False)
            if seq > 0:                 # rows before a publisher's first message were never seen
                st["missing"] += seq
            expected = seq
        if seq + n <= expected and n > 0:
            st["duplicates"] += n
            return None
        skip = 0
        if seq < expected:
            skip = expected - seq
            st["duplicates"] += skip
        elif seq > expected:
            st["missing"] += seq - expected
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
            t0 = time.perf_counter()
            self._cache = self.estimator.estimate()
            self.estimate_cost = time.perf_counter() - t0
            self._cache_version = self.version
        out = dict(self._cache)
        out["stream"] = self.stream_info()
        return out

    def current_estimate(self) -> dict[str, Any]:
        """A consistent estimate without holding the lock through a slow solve.

        Cheap kinds are solved under the lock. A kind whose last ``estimate()``
        took longer than :data:`SLOW_ESTIMATE` seconds is solved on an exact copy
        (``from_state(state())``, exact by the conformance suite) outside the
        lock, so samples keep flowing meanwhile.
        """
        with self.lock:
            if (self._cache_version == self.version and self._cache is not None) \
                    or self.estimate_cost < SLOW_ESTIMATE:
                return self.snapshot_estimate()
            version = self.version
            clone = type(self.estimator).from_state(self.estimator.state())
            stream = self.stream_info()
        t0 = time.perf_counter()
        est = clone.estimate()
        cost = time.perf_counter() - t0
        with self.lock:
            self.estimate_cost = cost
            if self._cache_version < version or self._cache is None:
                self._cache, self._cache_version = est, version
        out = dict(est)
        out["stream"] = stream
        return out

    def reset(self) -> None:
        with self.lock:
            self.estimator.reset()
            self.stream["resets"] += 1
            self.version += 1
            self.history.clear()
