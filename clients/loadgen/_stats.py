"""Figures for ``frisch loadgen``: percentiles, update-latency matching, /proc probes, progress.

Times are ``time.monotonic()`` seconds: on Linux that is CLOCK_MONOTONIC,
one clock for every process of the machine, so a put timed in a publisher
process and an estimate timed in the load generator's process compare directly.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Iterable, Sequence
from typing import Any, TextIO

import numpy as np

PERCENTILES = (("p50", 50.0), ("p90", 90.0), ("p99", 99.0), ("p999", 99.9))


def latency_summary(seconds: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """``{p50, p90, p99, p999, max, mean, count}`` in milliseconds (None when empty)."""
    arr = np.asarray(seconds, dtype=np.float64)
    out: dict[str, Any] = {name: None for name, _ in PERCENTILES}
    out.update(max=None, mean=None, count=int(arr.size))
    if arr.size:
        ms = arr * 1e3
        for name, q in PERCENTILES:
            out[name] = float(np.percentile(ms, q))
        out["max"] = float(ms.max())
        out["mean"] = float(ms.mean())
    return out


class Decimator:
    """A bounded list that keeps every ``stride``-th item, doubling ``stride`` when full."""

    __slots__ = ("cap", "items", "stride", "_n")

    def __init__(self, cap: int = 50_000) -> None:
        self.cap = max(2, cap)
        self.items: list[Any] = []
        self.stride = 1
        self._n = 0

    def offer(self) -> bool:
        """Whether the next item should be recorded (call once per candidate)."""
        take = self._n % self.stride == 0
        self._n += 1
        return take

    def add(self, item: Any) -> None:
        self.items.append(item)
        if len(self.items) >= self.cap:
            self.items = self.items[::2]
            self.stride *= 2


def match_update_latency(records: Iterable[tuple[str, str, int, float]],
                         arrivals: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]
                         ) -> tuple[np.ndarray, int]:
    """Sample published -> first estimate publication whose position includes it.

    ``records``: ``(session, pub, seq_end, t_put)``, one per timed message
    (``seq_end`` = seq + rows of that message). ``arrivals[(session, pub)]`` =
    ``(times, positions)`` of the estimate publications a watcher received,
    in arrival order. A message is included once the publisher's position
    (next expected row) reaches ``seq_end``. Returns ``(latencies in s,
    unmatched count)``.
    """
    grouped: dict[tuple[str, str], list[tuple[int, float]]] = {}
    for sess, pub, seq_end, t_put in records:
        grouped.setdefault((sess, pub), []).append((seq_end, t_put))
    out: list[np.ndarray] = []
    unmatched = 0
    for key, recs in grouped.items():
        arr = np.asarray(recs, dtype=np.float64)
        got = arrivals.get(key)
        if got is None or got[0].size == 0:
            unmatched += len(recs)
            continue
        times, pos = got
        pos = np.maximum.accumulate(pos.astype(np.float64))   # positions only move forward
        idx = np.searchsorted(pos, arr[:, 0], side="left")
        ok = idx < pos.size
        unmatched += int((~ok).sum())
        lat = times[idx[ok]] - arr[ok, 1]
        out.append(lat)
    lat = np.concatenate(out) if out else np.zeros(0)
    return lat, unmatched


# ------------------------------------------------------------------ /proc probe
_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


class ProcProbe:
    """CPU seconds and memory of one process, from /proc (Linux)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid

    def available(self) -> bool:
        return os.path.exists(f"/proc/{self.pid}/stat")

    def cpu_seconds(self) -> float | None:
        try:
            with open(f"/proc/{self.pid}/stat", encoding="ascii") as fh:
                text = fh.read()
        except OSError:
            return None
        fields = text[text.rindex(")") + 2:].split()
        # fields[11], fields[12] = utime, stime (fields 14 and 15 of proc(5))
        return (int(fields[11]) + int(fields[12])) / _CLK_TCK

    def memory_mb(self) -> dict[str, float | None]:
        """``{"rss": VmRSS, "hwm": VmHWM}`` in MiB."""
        out: dict[str, float | None] = {"rss": None, "hwm": None}
        try:
            with open(f"/proc/{self.pid}/status", encoding="ascii") as fh:
                for line in fh:
                    if line.startswith("VmRSS:"):
                        out["rss"] = int(line.split()[1]) / 1024.0
                    elif line.startswith("VmHWM:"):
                        out["hwm"] = int(line.split()[1]) / 1024.0
        except OSError:
            pass
        return out

    def cmdline(self) -> str:
        try:
            with open(f"/proc/{self.pid}/cmdline", "rb") as fh:
                return fh.read().replace(b"\0", b" ").decode("utf-8", "replace")
        except OSError:
            return ""


class CpuMeter:
    """CPU% of a process between ``start()`` and ``stop()`` (100 = one core)."""

    def __init__(self, probe: ProcProbe | None) -> None:
        self.probe = probe
        self._c0: float | None = None
        self._t0 = 0.0
        self.percent: float | None = None

    def start(self) -> None:
        if self.probe is not None:
            self._c0 = self.probe.cpu_seconds()
            self._t0 = time.monotonic()

    def stop(self) -> float | None:
        if self.probe is None or self._c0 is None:
            return None
        c1 = self.probe.cpu_seconds()
        dt = time.monotonic() - self._t0
        if c1 is None or dt <= 0:
            return None
        self.percent = 100.0 * (c1 - self._c0) / dt
        return self.percent


def load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


# ------------------------------------------------------------------ progress
def fmt_si(x: float) -> str:
    for unit, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(x) >= scale:
            return f"{x / scale:.2f}{unit}"
    return f"{x:.0f}"


class Progress:
    """One stderr line, rewritten in place; silent when disabled or not a tty."""

    def __init__(self, enabled: bool, stream: TextIO | None = None, width: int = 24) -> None:
        self.stream = stream or sys.stderr
        self.enabled = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.width = width
        self._last_len = 0

    def update(self, fraction: float, text: str) -> None:
        if not self.enabled:
            return
        f = min(max(fraction, 0.0), 1.0) if math.isfinite(fraction) else 0.0
        done = int(round(f * self.width))
        line = f"[{'#' * done}{'.' * (self.width - done)}] {text}"
        pad = max(0, self._last_len - len(line))
        self.stream.write("\r" + line + " " * pad)
        self.stream.flush()
        self._last_len = len(line)

    def note(self, text: str) -> None:
        """A phase message on its own line (also only on a tty)."""
        if not self.enabled:
            return
        self.finish()
        self.stream.write(text + "\n")
        self.stream.flush()

    def finish(self) -> None:
        if self.enabled and self._last_len:
            self.stream.write("\r" + " " * self._last_len + "\r")
            self.stream.flush()
            self._last_len = 0
