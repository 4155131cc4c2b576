"""Latency recording for ``frisch loadgen``: an HDR histogram, and the query schedule's core.

:class:`LatencyHistogram` keeps every sample (an HdrHistogram from the
``hdrh`` package, 1 µs to 60 s at 3 significant digits, so percentiles are
within 0.1 %) plus the exact ``max``, ``min``, sum and count beside it: no
sample is dropped and ``max`` is the largest value recorded, not a bucket
edge. It crosses a process pipe as :meth:`encode` / :meth:`decode`.

:func:`run_schedule` is the query loop's scheduling and measurement core, a
pure function of a clock, a sleep and the call it times, so that tests can
run it in virtual time. Query ``n`` is *due* at ``t0 + n / rate``; its latency
runs from that intended send time to the end of its reply stream, so a stall
that delays the queries after it shows up in them (no coordinated omission).
The time from the actual call to the end (the old, kinder measurement) is
kept as the *service* time.

>>> h = LatencyHistogram()
>>> for s in (0.001, 0.002, 0.250):
...     h.record(s)
>>> h.summary()["max"], h.summary()["count"]
(250.0, 3)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from hdrh.histogram import HdrHistogram

LOWEST_US = 1
HIGHEST_US = 60_000_000          # 60 s
SIGNIFICANT = 3
PERCENTILES = (("p50", 50.0), ("p90", 90.0), ("p99", 99.0), ("p999", 99.9))


class LatencyHistogram:
    """Latencies in seconds, stored in microseconds; every sample kept, exact max."""

    __slots__ = ("hist", "count", "total", "max", "min", "clamped")

    def __init__(self) -> None:
        self.hist = HdrHistogram(LOWEST_US, HIGHEST_US, SIGNIFICANT)
        self.count = 0
        self.total = 0.0
        self.max = -math.inf
        self.min = math.inf
        self.clamped = 0             # samples outside [1 µs, 60 s], recorded at the bound

    def record(self, seconds: float) -> None:
        us = int(round(seconds * 1e6))
        if us < LOWEST_US or us > HIGHEST_US:
            self.clamped += 1
            us = min(max(us, LOWEST_US), HIGHEST_US)
        self.hist.record_value(us)
        self.count += 1
        self.total += seconds
        if seconds > self.max:
            self.max = seconds
        if seconds < self.min:
            self.min = seconds

    def extend(self, seconds: Any) -> LatencyHistogram:
        for s in seconds:
            self.record(float(s))
        return self

    def merge(self, other: LatencyHistogram) -> None:
        self.hist.add(other.hist)
        self.count += other.count
        self.total += other.total
        self.max = max(self.max, other.max)
        self.min = min(self.min, other.min)
        self.clamped += other.clamped

    def percentile_ms(self, q: float) -> float | None:
        if not self.count:
            return None
        if q >= 100.0:
            return self.max * 1e3
        # the bucket's highest equivalent value, capped by the exact max
        return min(self.hist.get_value_at_percentile(q) / 1e3, self.max * 1e3)

    def summary(self) -> dict[str, Any]:
        """``{p50, p90, p99, p999, max, mean, count}`` in milliseconds (None when empty)."""
        out: dict[str, Any] = {name: self.percentile_ms(q) for name, q in PERCENTILES}
        empty = not self.count
        out.update(max=None if empty else self.max * 1e3,
                   mean=None if empty else self.total / self.count * 1e3,
                   count=self.count)
        return out

    def encode(self) -> dict[str, Any]:
        """A picklable form (the histogram's own compressed encoding)."""
        return {"hdr": self.hist.encode() if self.count else b"", "count": self.count,
                "total": self.total, "max": self.max, "min": self.min,
                "clamped": self.clamped}

    @classmethod
    def decode(cls, d: dict[str, Any]) -> LatencyHistogram:
        h = cls()
        if d.get("count"):
            h.hist = HdrHistogram.decode(d["hdr"])
        h.count = int(d.get("count", 0))
        h.total = float(d.get("total", 0.0))
        h.max = float(d.get("max", -math.inf))
        h.min = float(d.get("min", math.inf))
        h.clamped = int(d.get("clamped", 0))
        return h


def run_schedule(call: Callable[[], Any], *, rate: float, t0: float, deadline: float,
                 max_queries: int, clock: Callable[[], float],
                 sleep: Callable[[float], None], latency: LatencyHistogram,
                 service: LatencyHistogram | None = None,
                 on_result: Callable[[int, Any], None] | None = None) -> int:
    """Call ``call()`` at ``rate`` per second from ``t0`` until ``deadline``; -> calls made.

    One call at a time. Call ``n`` is due at ``t0 + n / rate``: the loop
    sleeps until then (at most 50 ms per sleep, so that the deadline is
    checked), or calls at once when it is late. ``latency`` gets
    ``end - due`` (from the intended send time), ``service`` ``end - start``
    (from the actual call). ``on_result(n, result)`` sees each call's result.
    """
    n = 0
    while n < max_queries:
        now = clock()
        if now >= deadline:
            break
        due = t0 + n / rate
        if now < due:
            sleep(min(due - now, 0.05))
            continue
        result = call()
        end = clock()
        latency.record(end - due)
        if service is not None:
            service.record(end - now)
        n += 1
        if on_result is not None:
            on_result(n, result)
    return n


def queries_due(rate: float, t0: float, deadline: float, max_queries: int) -> int:
    """Queries the schedule calls for in ``[t0, deadline)`` (at most ``max_queries``)."""
    if rate <= 0 or deadline <= t0:
        return 0
    return min(max_queries, int(math.ceil((deadline - t0) * rate - 1e-9)))
