"""Sessions fed from keys that sensors already publish on (``source`` / ``source_format``).

A session created with ``{"source": "sensors/line-1/flow", "source_format": "json"}``
takes every message published on that key expression as one or more rows,
through the same ingest worker, grouping and bad-input rules as ``@samples``.
The two keys belong to the session, not to the estimator: :func:`split_source`
takes them out of the config before the estimator sees it, the ``@config``
reply and snapshots keep them, and a restored session subscribes again.

Scaling: one zenoh subscriber per *distinct* source key expression, shared by
every session that names it, each with a bounded ``FifoChannel`` (Rust, no
Python thread, no GIL per message) that the ingest worker pulls in its passes,
as it pulls the ``@samples`` channel. Order is kept per source subscriber
(one channel, one worker); there is no ordering between a source and
``@samples``, nor between two sources, and rows from several keys are never
aligned into one row (docs/interop.md).

>>> split_source({"n": 3, "source": "sensors/a", "source_format": "csv"}, "frisch")
({'n': 3}, {'source': 'sensors/a', 'source_format': 'csv'})
>>> split_source({"n": 3}, "frisch")
({'n': 3}, None)
>>> try:
...     split_source({"source": "frisch/x/@samples"}, "frisch")
... except Exception as exc:
...     print(exc.code, exc.message)
invalid_config source: 'frisch/x/@samples' overlaps the daemon's own key space under 'frisch'
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import zenoh

from frisch import wire

from .errors import DaemonError

if TYPE_CHECKING:
    from .config import Limits

SOURCE_KEYS = ("source", "source_format")
SOURCE_FORMATS = ("json", "csv", "f64", "msgpack")
DEFAULT_FORMAT = "json"
CHANNEL_CAPACITY = 1024      # messages waiting per source subscriber (back-pressure beyond)


def check_source(source: Any, source_format: Any, prefix: str) -> dict[str, str]:
    """``{source, source_format}`` validated; DaemonError ``invalid_config`` otherwise."""
    if not isinstance(source, str) or not source:
        raise DaemonError("invalid_config", f"source: a key expression (a string) expected, "
                                            f"got {source!r}")
    fmt = DEFAULT_FORMAT if source_format is None else source_format
    if fmt not in SOURCE_FORMATS:
        raise DaemonError("invalid_config", f"source_format must be one of "
                                            f"{', '.join(SOURCE_FORMATS)}, got {fmt!r}")
    try:
        ke = zenoh.KeyExpr(source)
    except Exception as exc:
        raise DaemonError("invalid_config", f"source: {source!r} is not a valid key "
                                            f"expression ({exc})") from None
    if str(ke) != source:
        raise DaemonError("invalid_config", f"source: {source!r} is not a canonical key "
                                            f"expression (write {str(ke)!r})")
    own = [f"{prefix}/**", f"{prefix}/@daemon/**",
           *(wire.channel_key(prefix, "**", c) for c in (*wire.CHANNELS, "estimate/json"))]
    if any(ke.intersects(zenoh.KeyExpr(k)) for k in own):
        raise DaemonError("invalid_config", f"source: {source!r} overlaps the daemon's own "
                                            f"key space under {prefix!r}")
    return {"source": source, "source_format": fmt}


def split_source(config: Mapping[str, Any], prefix: str
                 ) -> tuple[dict[str, Any], dict[str, str] | None]:
    """``(estimator config, {source, source_format} or None)`` from a session config."""
    config = dict(config)
    source = config.pop("source", None)
    fmt = config.pop("source_format", None)
    if source is None:
        if fmt is not None:
            raise DaemonError("invalid_config", "source_format: given without a source")
        return config, None
    return config, check_source(source, fmt, prefix)


class SourcePayload(bytes):
    """A message from a source subscriber, as the ingest worker queues it."""

    source: Source


class Source:
    """One subscriber on ``keyexpr`` and the names of the sessions it feeds."""

    __slots__ = ("keyexpr", "names", "subscriber", "handler")

    def __init__(self, keyexpr: str) -> None:
        self.keyexpr = keyexpr
        self.names: tuple[str, ...] = ()
        self.subscriber: Any = None
        self.handler: Any = None


class Sources:
    """The source subscribers of one daemon (declared once zenoh is open).

    ``attach``/``detach`` come from the registry (query threads, snapshot
    restore); ``channels`` is replaced, never changed in place, so the ingest
    worker reads it without a lock.
    """

    def __init__(self, capacity: int = CHANNEL_CAPACITY) -> None:
        self.capacity = capacity
        self._lock = threading.Lock()
        self._by_key: dict[str, Source] = {}
        self._z: zenoh.Session | None = None
        self.channels: tuple[Source, ...] = ()

    def __len__(self) -> int:
        return len(self._by_key)

    def _declare(self, src: Source) -> None:
        assert self._z is not None
        src.subscriber = self._z.declare_subscriber(
            src.keyexpr, zenoh.handlers.FifoChannel(self.capacity))
        src.handler = src.subscriber.handler

    @staticmethod
    def _undeclare(src: Source) -> None:
        sub, src.subscriber = src.subscriber, None
        if sub is not None:
            try:
                sub.undeclare()
            except Exception:
                pass

    def _publish(self) -> None:
        self.channels = tuple(s for s in self._by_key.values() if s.subscriber is not None)

    def attach(self, name: str, keyexpr: str) -> None:
        """Session ``name`` takes the messages on ``keyexpr`` (subscribes on first use)."""
        with self._lock:
            src = self._by_key.get(keyexpr)
            if src is None:
                src = Source(keyexpr)
                if self._z is not None:
                    self._declare(src)
                self._by_key[keyexpr] = src
            if name not in src.names:
                src.names = (*src.names, name)
            self._publish()

    def detach(self, name: str, keyexpr: str) -> None:
        """Session ``name`` no longer takes ``keyexpr`` (the last one undeclares it)."""
        with self._lock:
            src = self._by_key.get(keyexpr)
            if src is None:
                return
            src.names = tuple(n for n in src.names if n != name)
            if not src.names:
                del self._by_key[keyexpr]
                self._undeclare(src)
            self._publish()

    def start(self, z: zenoh.Session) -> None:
        """Declare the subscribers of every source attached so far (snapshot restore)."""
        with self._lock:
            self._z = z
            for src in self._by_key.values():
                if src.subscriber is None:
                    self._declare(src)
            self._publish()

    def stop(self) -> None:
        """Undeclare every subscriber (the worker then drains what they queued)."""
        with self._lock:
            self._z = None
            for src in self._by_key.values():
                self._undeclare(src)

    def status(self) -> dict[str, Any]:
        with self._lock:
            return {"subscribers": len(self._by_key),
                    "sessions": sum(len(s.names) for s in self._by_key.values())}


def source_samples(payload: bytes, fmt: str, width: int, lim: Limits) -> wire.Samples:
    """A source message in ``fmt`` (``json``, ``csv``, ``f64``, ``msgpack``) -> Samples.

    ``json`` takes a bare number too (a one-column session); ``f64`` is raw
    little-endian float64, ``width`` values a row. Raises WireError.
    """
    rows_limit, cols_limit = lim.max_rows_per_message, lim.max_width
    if fmt == "msgpack":
        return wire.parse_samples(payload, rows_limit, cols_limit)
    if fmt == "f64":
        rows = wire.decode_f64_samples(payload, width, max_rows=rows_limit)
        return wire.Samples(None, bytes(payload), rows.shape[0], width, None, None)
    rows, pub, seq = wire.decode_text_samples(payload, fmt, max_rows=rows_limit,
                                              max_cols=cols_limit, allow_scalar=True)
    return wire.Samples(rows, None, rows.shape[0], rows.shape[1], pub, seq)
