"""Structured logs: one line per event, ``key=value`` pairs (logfmt).

``event`` and, where there is one, ``session`` and ``code`` are always fields,
so ``grep code=bad_width`` finds every such event. Repeated events of the same
(event, session, code) are rate-limited to one line per second, with the count
of suppressed lines on the next one.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, TextIO

LEVELS = {"debug": 10, "info": 20, "warn": 30, "error": 40}
_level = LEVELS["info"]
_lock = threading.Lock()
_last: dict[tuple, list[float]] = {}
_stream = sys.stderr


def set_level(name: str) -> None:
    global _level
    _level = LEVELS.get(name, 20)


def set_stream(stream: TextIO) -> TextIO:
    """Write log lines to ``stream`` from now on (default stderr); returns the previous one."""
    global _stream
    with _lock:
        previous, _stream = _stream, stream
    return previous


def _fmt(value: Any) -> str:
    s = str(value)
    if not s or any(c in s for c in ' "=\n\t'):
        s = '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    return s


def log(event: str, level: str = "info", *, limit_key: tuple | None = None, **fields: Any) -> None:
    if LEVELS.get(level, 20) < _level:
        return
    now = time.time()
    suppressed = 0
    if limit_key is not None:
        key = (event, *limit_key)
        with _lock:
            entry = _last.get(key)
            if entry is not None and now - entry[0] < 1.0:
                entry[1] += 1
                return
            if entry is not None:
                suppressed = int(entry[1])
            if len(_last) > 10_000:
                _last.clear()
            _last[key] = [now, 0]
    parts = [f"ts={now:.3f}", f"level={level}", f"event={event}"]
    parts += [f"{k}={_fmt(v)}" for k, v in fields.items() if v is not None]
    if suppressed:
        parts.append(f"suppressed={suppressed}")
    line = " ".join(parts)
    with _lock:
        print(line, file=_stream, flush=True)
