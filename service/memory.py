"""Freed heap memory handed back to the kernel: glibc's ``malloc_trim(0)`` every few seconds.

An ingest pass allocates its messages, their decoded rows and the stacked
arrays of its updates, then frees them. glibc keeps freed heap pages for the
next allocation, and returns them only from the top of the heap, past a
threshold that itself grows with the largest block freed so far. So the
daemon's RSS is a high-water mark: it steps up after an unusually large pass
and stays there. Measured 2026-12-18 on ``monitoring`` (80 000 msg/s, ten
minutes, RSS every 10 s): one run went 83.7 MB at 60 s to 106.2 MB at 600 s
(+27 %, in three steps at 130, 180 and 260 s), and a 300 s run's step at 75 s
was all the main heap (13.0 → 20.6 MB, read from ``/proc/<pid>/smaps``). A
fixed mmap threshold (``MALLOC_MMAP_THRESHOLD_=131072``) still stepped, by
18 % at 420-460 s. With ``malloc_trim(0)`` every 10 s the same load stayed
between 97 and 112 MB with no trend: a median of 106.0 MB over 60-600 s
against 106.1 MB at 60 s (``docs/figures.md``, 2026-12-18 01:26).

``malloc_trim`` walks every arena and ``madvise``\\ s its free pages away; it
took up to 8.5 ms a call under that load. It runs on a thread of its own and
ctypes releases the GIL for the call, so the loops go on, except for an
allocation that waits for the arena being walked. ``malloc_trim_interval``
(seconds, 0: off) sets the period. Where the C library has no ``malloc_trim``
(musl, macOS) the trimmer reports ``available: false`` and does nothing.
"""

from __future__ import annotations

import ctypes
import threading
import time
from collections.abc import Callable
from typing import Any

from . import logs


def glibc_trim() -> Callable[[], int] | None:
    """The C library's ``malloc_trim(0)`` as a callable returning its result, or None."""
    try:
        libc = ctypes.CDLL(None)
        fn = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_size_t]
    fn.restype = ctypes.c_int
    return lambda: int(fn(0))


class Trimmer:
    """A thread calling ``trim`` every ``interval`` seconds (0: never) until :meth:`stop`.

    ``trim`` defaults to :func:`glibc_trim`; it returns 1 when it released
    memory. :meth:`status` counts the calls, those that released memory, and
    their time (the longest call in ms: what an allocating loop may wait).
    """

    def __init__(self, interval: float, trim: Callable[[], int] | None = None) -> None:
        self.interval = interval
        self._trim = trim if trim is not None else glibc_trim()
        self.trims = 0
        self.released = 0
        self.seconds = 0.0
        self.max_seconds = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def available(self) -> bool:
        return self._trim is not None

    def start(self) -> None:
        if self.interval <= 0 or self._trim is None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="frischd-trim", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def trim_once(self) -> bool:
        """One ``malloc_trim(0)``, timed and counted. -> whether it released memory."""
        if self._trim is None:
            return False
        t0 = time.perf_counter()
        released = self._trim()
        took = time.perf_counter() - t0
        self.trims += 1
        self.released += bool(released)
        self.seconds += took
        self.max_seconds = max(self.max_seconds, took)
        return bool(released)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                self.trim_once()
            except Exception as exc:      # never again: a trim that raises would every time
                logs.log("internal_error", "error", code="internal", part="memory",
                         message=repr(exc))
                return

    def status(self) -> dict[str, Any]:
        """The ``memory`` part of the daemon's status reply."""
        return {"memory": {"malloc_trim_interval": self.interval, "available": self.available,
                           "trims": self.trims, "released": self.released,
                           "trim_seconds": round(self.seconds, 6),
                           "trim_max_ms": round(1e3 * self.max_seconds, 3)}}
