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

import estimators


class Session:
    __slots__ = (
        "name", "kind", "estimator", "lock", "created", "version", "published_version",
        "last_publish", "_cache", "_cache_version", "history", "stream", "publishers",
        "errors", "last_update", "max_publishers",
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

    # ------------------------------------------------------------------ ingest
    def ingest(self, rows: np.ndarray, pub: str | None, seq: int | None) -> tuple[int, str | None]:
        """Apply one batch. Returns ``(accepted rows, error code or None)``.

        Sequence numbers count rows per publisher: a message starting past the
        expected row counts the gap as ``missing``; rows already seen count as
        ``duplicates`` and are not applied again (replays, reconnects). A batch
        the estimator rejects advances the publisher's position (the rows did
        arrive) but leaves the estimator as it was.
        """
        n = rows.shape[0]
        with self.lock:
            st = self.stream
            st["messages"] += 1
            if pub is not None and seq is not None:
                expected = self.publishers.get(pub)
                if expected is None:
                    if len(self.publishers) >= self.max_publishers:
                        self.publishers.popitem(last=False)
                    # first message of a publisher: rows before it were never seen
                    if seq > 0:
                        st["missing"] += seq
                    expected = seq
                if seq + n <= expected:            # entirely a replay
                    st["duplicates"] += n
                    return 0, None
                if seq < expected:                  # partial overlap
                    skip = expected - seq
                    st["duplicates"] += skip
                    rows = rows[skip:]
                elif seq > expected:
                    st["missing"] += seq - expected
                self.publishers[pub] = seq + n
                self.publishers.move_to_end(pub)
            try:
                self.estimator.update(rows)
            except estimators.EstimatorError as exc:
                st["rejected"] += rows.shape[0]
                self._error(exc.code)
                return 0, exc.code
            st["samples"] += rows.shape[0]
            self.version += 1
            self.last_update = time.time()
            return rows.shape[0], None

    def _error(self, code: str) -> None:
        self.stream["errors"] += 1
        self.errors[code] = self.errors.get(code, 0) + 1

    def count_error(self, code: str) -> None:
        with self.lock:
            self.stream["messages"] += 1
            self._error(code)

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
            est = self.estimator.estimate()
            self._cache = est
            self._cache_version = self.version
        out = dict(self._cache)
        out["stream"] = self.stream_info()
        return out

    def reset(self) -> None:
        with self.lock:
            self.estimator.reset()
            self.stream["resets"] += 1
            self.version += 1
            self.history.clear()
