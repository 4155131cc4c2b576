"""Structured logs through the stdlib :mod:`logging`: one logfmt line per event.

Every part logs on its module's logger (``frisch.service.ingest``,
``frisch.service.snapshot``, ...), children of ``frisch``. A record carries
``event`` and its fields (``record.event``, ``record.fields``); where there is
one, ``session`` and ``code`` are fields, so ``grep code=bad_width`` finds
every such event. The pieces are standard ones:

* :class:`LogfmtFormatter` renders ``ts=... level=... event=... key=value ...``;
* :class:`RateLimitFilter` (on every module logger, so it holds for any
  handler) lets repeats of the same (event, session, code) through once per
  second, with the count of the suppressed ones (``suppressed=N``) on the
  next line;
* ``frischd`` installs a stderr handler with that formatter
  (:func:`install_handler`); an application that embeds
  :class:`~frisch.service.Daemon` attaches its own handlers to the
  ``frisch`` logger (or the root logger) instead. Without one, nothing is
  printed (a ``NullHandler``, as for any library).

``log(event, level, **fields)`` is the convenience the call sites use: it
logs on the caller's module logger.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from typing import Any, TextIO

ROOT = "frisch"
LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warn": logging.WARNING,
          "error": logging.ERROR}
NAMES = {logging.DEBUG: "debug", logging.INFO: "info", logging.WARNING: "warn",
         logging.ERROR: "error", logging.CRITICAL: "error"}
MAX_KEYS = 10_000       # rate-limit entries kept (then forgotten at once)

_root = logging.getLogger(ROOT)
_root.addHandler(logging.NullHandler())
_lock = threading.Lock()
_handler: logging.Handler | None = None     # the one install_handler() put up


def _fmt(value: Any) -> str:
    s = str(value)
    if not s or any(c in s for c in ' "=\n\t'):
        s = '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    return s


def logfmt(event: str, fields: dict[str, Any]) -> str:
    """``event=E k=v ...`` (fields that are None are left out; values quoted as logfmt)."""
    parts = [f"event={event}"]
    parts += [f"{k}={_fmt(v)}" for k, v in fields.items() if v is not None]
    return " ".join(parts)


class RateLimitFilter(logging.Filter):
    """At most one record per second per ``record.limit_key``; counts the others.

    Records without a ``limit_key`` attribute pass. The record that passes
    after suppressed ones gets ``record.suppressed = N``.
    """

    def __init__(self, interval: float = 1.0) -> None:
        super().__init__()
        self.interval = interval
        self._last: dict[tuple, list[float]] = {}
        self._lock = threading.Lock()

    def filter(self, record: logging.LogRecord) -> bool:
        key = getattr(record, "limit_key", None)
        if key is None or getattr(record, "limit_checked", False):
            return True
        allowed, suppressed = self.allow(key, record.created)
        if allowed and suppressed:
            record.suppressed = suppressed
        return allowed

    def allow(self, key: tuple, now: float) -> tuple[bool, int]:
        """Whether a record of ``key`` at ``now`` passes, and how many were suppressed."""
        with self._lock:
            entry = self._last.get(key)
            if entry is not None and now - entry[0] < self.interval:
                entry[1] += 1
                return False, 0
            suppressed = int(entry[1]) if entry is not None else 0
            if len(self._last) >= MAX_KEYS:
                self._last.clear()
            self._last[key] = [now, 0]
        return True, suppressed


class LogfmtFormatter(logging.Formatter):
    """``ts=1700000000.123 level=warn event=bad_samples session=a code=bad_width ...``.

    A record that did not come through :func:`log` (another library's, an
    embedding application's) is shown as ``event=log logger=... message=...``.
    """

    def format(self, record: logging.LogRecord) -> str:
        event = getattr(record, "event", None)
        if event is None:
            body = logfmt("log", {"logger": record.name, "message": record.getMessage()})
        else:
            body = logfmt(event, getattr(record, "fields", {}))
        line = f"ts={record.created:.3f} level={NAMES.get(record.levelno, 'info')} {body}"
        suppressed = getattr(record, "suppressed", 0)
        if suppressed:
            line += f" suppressed={suppressed}"
        if record.exc_info and event is None:
            line += " trace=" + _fmt(self.formatException(record.exc_info))
        return line


class _Stderr:
    """Whatever ``sys.stderr`` is when a line is written (tests swap it)."""

    def write(self, text: str) -> int:
        return sys.stderr.write(text)

    def flush(self) -> None:
        sys.stderr.flush()


RATE_LIMIT = RateLimitFilter()
_loggers: dict[str, logging.Logger] = {}


def get_logger(name: str) -> logging.Logger:
    """The logger ``name`` with the shared rate-limit filter (``frisch.service.x``)."""
    lg = _loggers.get(name)
    if lg is None:
        lg = logging.getLogger(name if name.startswith(ROOT) else f"{ROOT}.{name}")
        if RATE_LIMIT not in lg.filters:
            lg.addFilter(RATE_LIMIT)
        _loggers[name] = lg
    return lg


def log(event: str, level: str = "info", *, limit_key: tuple | None = None,
        logger: str | None = None, **fields: Any) -> None:
    """Log ``event`` with ``fields`` on the caller's module logger (or ``logger``).

    ``limit_key`` (e.g. ``(session, code)``) rate-limits repeats of the event
    with that key to one line per second.
    """
    if logger is None:
        logger = sys._getframe(1).f_globals.get("__name__", ROOT)
    lg = get_logger(logger)
    levelno = LEVELS.get(level, logging.INFO)
    if not lg.isEnabledFor(levelno):
        return
    extra: dict[str, Any] = {"event": event, "fields": fields, "limit_key": None}
    if limit_key is not None:
        # the filter's decision before a record is made: a flood of repeats (bad
        # samples from a hostile publisher) costs a dict lookup each, not a LogRecord
        key = (event, *limit_key)
        allowed, suppressed = RATE_LIMIT.allow(key, time.time())
        if not allowed:
            return
        extra.update(limit_key=key, limit_checked=True, suppressed=suppressed)
    lg.log(levelno, "%s", _Lazy(event, fields), extra=extra, stacklevel=2)


class _Lazy:
    """The record's message (logfmt of the event), rendered only when a handler asks."""

    __slots__ = ("event", "fields")

    def __init__(self, event: str, fields: dict[str, Any]) -> None:
        self.event, self.fields = event, fields

    def __str__(self) -> str:
        return logfmt(self.event, self.fields)


def set_level(name: str) -> None:
    """The level of every ``frisch`` logger: ``debug``, ``info``, ``warn`` or ``error``."""
    _root.setLevel(LEVELS.get(name, logging.INFO))


def install_handler(stream: TextIO | None = None, level: str | None = None) -> logging.Handler:
    """frischd's handler: logfmt lines on ``stream`` (stderr) for the ``frisch`` loggers.

    Installed once; a second call changes the stream (and level) of the same handler.
    """
    global _handler
    with _lock:
        if _handler is None:
            _handler = logging.StreamHandler(stream or _Stderr())
            _handler.setFormatter(LogfmtFormatter())
            _root.addHandler(_handler)
        elif stream is not None:
            _handler.setStream(stream)
    if level is not None:
        set_level(level)
    elif _root.level == logging.NOTSET:
        set_level("info")
    return _handler


def remove_handler() -> None:
    """Take frischd's handler off again (tests; an embedding application's choice)."""
    global _handler
    with _lock:
        if _handler is not None:
            _root.removeHandler(_handler)
            _handler = None


def set_stream(stream: TextIO) -> TextIO:
    """Write frischd's log lines to ``stream`` from now on; returns the previous stream.

    Installs frischd's handler if it is not installed yet.
    """
    handler = install_handler()
    assert isinstance(handler, logging.StreamHandler)
    with _lock:
        previous = handler.stream
        handler.setStream(stream)
    return previous
