"""``@estimate`` queries answered by the thread that already holds the GIL.

Under ingest, a query answered by a zenoh callback first waits for the GIL:
the callback's thread cannot run a line of Python until the ingest worker or
a publication pass gives the GIL away (:mod:`.handoff`), and each ``reply``
gives it back and waits again. The queries of the ``monitoring`` load waited
~2 ms at the median and 6-9 ms at p99 that way, although answering one from
its cached reply takes ~50 µs.

So the ``@estimate`` queryable puts its queries into a bounded zenoh
``FifoChannel`` (in Rust: a waiting query needs no GIL), and the loops that
hold the GIL take them out at their pauses (:meth:`QueryInbox.poll`, from
:meth:`.Handoff.pause`: points where the loop holds no session lock) and
answer them on the spot. A query then waits for the loop's next pause, at
most a few hundred µs, instead of for the GIL.

A query that a loop should not answer (``cheap(query)`` false: a wildcard
over many sessions, whose 1 000 replies take ~13 ms, or a session whose
estimate takes ``SLOW_ESTIMATE`` or more, up to its 1 s budget) would hold
up ingest for every session, so a loop hands it to the inbox's own thread
and wakes it. That thread also answers what waits when no loop paused for
``SERVE_AFTER`` (it looks every ``SERVE_EVERY``): a stretch without pauses,
a stall. Answering sooner made it the slowest path, fighting the loops for
the GIL. When no loop has paused for ``IDLE_AFTER``, it waits in the
channel's blocking ``recv()`` instead (no wake-ups while the daemon is
idle), and the loops leave the channel alone until it is back; so the first
query after idle is answered as a callback's was. The worker's gather wait
(:meth:`QueryInbox.wait`) looks every ``WAIT_SLICE`` meanwhile.
"""

from __future__ import annotations

import collections
import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

import zenoh

from . import logs

CAPACITY = 1024       # queries waiting in zenoh's channel; more wait in zenoh's reception
SERVE_EVERY = 0.001   # seconds between the inbox thread's own looks while loops run
SERVE_AFTER = 0.003   # seconds without a loop's look before that thread answers itself
WAIT_SLICE = 0.0005   # seconds: a loop's wait (the worker's gather) looks this often
IDLE_AFTER = 0.05     # seconds without a loop's pause before the inbox thread blocks


class QueryInbox:
    """One queryable's channel, answered by the loops at their pauses and by one thread.

    ``handle(query)`` answers a query completely (replies, errors, counting);
    ``cheap(query)`` tells whether a loop may answer it (its solves are
    quick). ``declare(z, key)`` declares the queryable and starts the thread;
    ``stop()`` undeclares it (queries still waiting get no reply but zenoh's
    final one).
    """

    def __init__(self, handle: Callable[[zenoh.Query], None],
                 cheap: Callable[[zenoh.Query], bool]) -> None:
        self._handle = handle
        self._cheap = cheap
        self._queryable: Any = None
        self._channel: Any = None            # the queryable's handler: recv, try_recv
        self._slow: collections.deque = collections.deque()   # handed to the thread
        self._lock = threading.Lock()        # a loop's look at the channel vs blocking
        self._blocking = False               # the thread waits in recv(): loops keep out
        self._active_at = time.perf_counter()   # the last loop pause
        self._looked_at = 0.0                   # the last look by a loop (pause or wait)
        self._stopped = threading.Event()
        self._handed = threading.Event()     # a loop handed a query over: wake the thread
        self._thread = threading.Thread(target=self._serve, name="frischd-queries",
                                        daemon=True)
        self.inline = 0      # queries answered by a loop at its pause
        self.threaded = 0    # queries answered by the inbox's thread

    def declare(self, z: zenoh.Session, key: str) -> None:
        self._queryable = z.declare_queryable(key, zenoh.handlers.FifoChannel(CAPACITY))
        self._channel = self._queryable.handler
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stopped.set()
        queryable, self._queryable = self._queryable, None
        if queryable is not None:
            try:
                queryable.undeclare()     # a blocking recv() raises: the thread ends
            except Exception:
                pass
        if self._thread.is_alive():
            self._thread.join(timeout=timeout)

    def status(self) -> dict[str, int]:
        return {"inline": self.inline, "threaded": self.threaded,
                "handed_over": len(self._slow)}

    def poll(self) -> None:
        """At a loop's pause, with no session lock held: answer the queries that wait.

        Cheap ones here, on the loop's thread; slow ones go to the inbox's thread.
        """
        self._active_at = time.perf_counter()
        self._look()

    def wait(self, event: threading.Event, timeout: float) -> bool:
        """``event.wait(timeout)`` for a loop that has nothing to do for a moment (the
        worker gathering samples): while loops run, it answers the queries that come
        meanwhile, every ``WAIT_SLICE``. Not counted as activity: an idle worker's
        gathers do not keep the inbox's thread from blocking."""
        now = time.perf_counter()
        if self._blocking or now - self._active_at > IDLE_AFTER:
            return event.wait(timeout)
        end = now + timeout
        while now < end:
            if event.wait(min(WAIT_SLICE, end - now)):
                return True
            self._look()
            now = time.perf_counter()
        return False

    def _look(self) -> None:
        if self._blocking or self._channel is None or not self._lock.acquire(False):
            return
        try:
            self._looked_at = time.perf_counter()
            self._drain(inline=True)
        finally:
            self._lock.release()

    def _drain(self, inline: bool) -> None:
        channel = self._channel
        while True:
            try:
                query = channel.try_recv()
            except Exception:          # undeclared and drained
                return
            if query is None:
                return
            if inline and not self._cheap(query):
                self._slow.append(query)
                self._handed.set()     # the inbox's thread takes it now, not at its tick
                continue
            if inline:
                self.inline += 1
            else:
                self.threaded += 1
            self._answer(query)

    def _answer(self, query: zenoh.Query) -> None:
        try:
            self._handle(query)
        except Exception as exc:       # the handler replies its own errors: a bug here
            logs.log("internal_error", "error", code="internal", message=repr(exc),
                     trace=traceback.format_exc(limit=4))

    def _serve(self) -> None:
        channel = self._channel
        slow = self._slow
        while not self._stopped.is_set():
            while slow:
                self.threaded += 1
                self._answer(slow.popleft())
            with self._lock:
                idle = not slow and time.perf_counter() - self._active_at > IDLE_AFTER
                if idle:
                    self._blocking = True
            if idle:
                try:
                    query = channel.recv()    # the GIL is free while it waits
                except Exception:             # undeclared: the daemon stops
                    return
                finally:
                    self._blocking = False
                self.threaded += 1
                self._answer(query)
                continue
            if self._handed.wait(SERVE_EVERY):
                self._handed.clear()
                continue                         # answer what was handed over first
            if time.perf_counter() - max(self._active_at, self._looked_at) < SERVE_AFTER:
                continue         # a loop looked meanwhile: it answers, without a GIL handoff
            with self._lock:
                self._drain(inline=False)
