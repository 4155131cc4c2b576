"""When the daemon's long loops give the GIL away: mostly while a query handler runs.

The ingest worker and the publication passes hold the GIL for long stretches
of small numpy calls. A query handler that wants the GIL meanwhile gets it
in two ways: CPython's forced switch after ``switch_interval`` (0.5 ms in the
daemon), and a voluntary ``time.sleep(0)`` of the loop, which releases the
GIL long enough (~60-130 µs here, Linux timer slack) for the waiting thread
to wake and take it. A handler takes the GIL several times (each ``reply``
gives it back), so the voluntary yields are what keep a query's latency
near the network's.

But a yield costs its ~60-130 µs whether or not anybody waits. Measured
2026-12-17 on a pass of 18 000 one-row messages into 200 ``bbrf`` sessions,
with no query at all: 247 yields took 17 ms of a 100 ms pass, and the
publication pass slept ~65 µs per published session. So the loops yield
every ``YIELD_EVERY`` of their work (100 µs for ingest, 300 µs for
publications) only while :meth:`Handoff.waiting` says a handler is in
flight: one that entered (it holds or waits for the GIL, between its zenoh
calls) and has not returned. While none is, they yield every
``IDLE_EVERY`` (1 ms), so that a query that has not yet run a line of Python,
and so cannot be counted, still gets the GIL within about that. (It cannot
count on the forced switch alone: a loop that releases and retakes the GIL in
its zenoh and lock calls resets the waiter's timeout each time, and queries
starved without yields: p99 18.6 ms, issue 12's records.)

With ``inline_queries`` (the default), ``@estimate`` queries do not wait for
the GIL at all: :meth:`Handoff.pause` first lets the loop answer the ones
waiting in the query inbox's channel (:mod:`.inbox`, ``Handoff.inbox``), which is why
every pause must come where the loop holds no session lock. The yields then
serve the handlers that still run on other threads: the lifecycle and status
callbacks, and the wildcards and slow sessions that the inbox's thread
answers.

A handler that replies for many sessions (a wildcard, a ``?bundle``) gives the
GIL back at every ``reply`` and retook it against a busy loop ~100-300 µs
later each time: 1 000 replies took 0.3 s. Around such a stretch it is
:meth:`Handoff.urgent`, and the loops, at their next pause, wait for it
(the GIL is then free) for at most ``URGENT_WAIT``, then work at least as
long as they waited before they wait again: wildcard polls can take about
half of their time, no more. ``wildcard-busy`` exact per-session p99 went
from 346-386 to 256-261 ms (docs/figures.md).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .inbox import QueryInbox

IDLE_EVERY = 0.001     # seconds of a loop's work between yields while no handler is in flight
URGENT_WAIT = 0.02     # seconds a loop waits at most for an urgent handler (then works as long)


class Handoff:
    """Which query handlers are in flight, for the loops that decide to yield the GIL."""

    def __init__(self) -> None:
        # thread idents of the handlers running now; set.add and set.discard are one
        # C call each under the GIL, so handlers on several threads need no lock
        self._active: set[int] = set()
        self._urgent: set[int] = set()          # of those, the ones in an urgent stretch
        self._calm = threading.Event()          # set while no handler is urgent
        self._calm.set()
        self._next_wait: dict[int, float] = {}  # loop thread -> when it may wait again
        #: the query inbox whose waiting queries the loops answer at every pause (no
        #: session lock held: :meth:`.QueryInbox.poll`), when the daemon has one
        self.inbox: QueryInbox | None = None

    @contextmanager
    def handler(self) -> Iterator[None]:
        """Around one query handler: counted in flight until it returns or raises."""
        ident = threading.get_ident()
        self._active.add(ident)
        try:
            yield
        finally:
            self._active.discard(ident)

    @contextmanager
    def urgent(self) -> Iterator[None]:
        """Around a handler's long stretch of GIL work (a wildcard's solves and replies):
        the loops wait for it at their next pause, up to ``URGENT_WAIT``."""
        ident = threading.get_ident()
        self._urgent.add(ident)
        self._calm.clear()
        try:
            yield
        finally:
            self._urgent.discard(ident)
            if not self._urgent:
                self._calm.set()

    def waiting(self) -> bool:
        """Whether a handler is in flight (and may be waiting for the GIL)."""
        return bool(self._active)

    def idle(self, event: threading.Event, timeout: float) -> bool:
        """``event.wait(timeout)`` for a loop with nothing to do for a moment (the worker
        gathering samples), answering the inbox's queries meanwhile
        (:meth:`.QueryInbox.wait`)."""
        inbox = self.inbox
        return event.wait(timeout) if inbox is None else inbox.wait(event, timeout)

    def pause(self, last: float, every: float) -> float:
        """Answer the inbox's waiting queries (:meth:`.QueryInbox.poll`), then yield the GIL
        (``time.sleep(0)``) if ``every`` seconds passed since ``last`` (a ``perf_counter``)
        while a handler is in flight, or ``IDLE_EVERY`` while none is; returns the new
        ``last``. Called only where the loop holds no session lock."""
        inbox = self.inbox
        if inbox is not None:
            inbox.poll()
        now = time.perf_counter()
        if self._urgent:
            me = threading.get_ident()
            if now >= self._next_wait.get(me, 0.0):
                # an urgent handler runs: wait for it (the GIL is free meanwhile), at most
                # URGENT_WAIT, then work at least as long before waiting again, so that
                # wildcard polls can take at most about half of a loop's time
                self._calm.wait(URGENT_WAIT)
                end = time.perf_counter()
                self._next_wait[me] = end + (end - now)
                return end
        if now - last > (every if self._active else IDLE_EVERY):
            time.sleep(0)
            return now
        return last
