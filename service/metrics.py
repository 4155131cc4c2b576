"""Metrics: rates over the last second, on the status key and as Prometheus text.

Every figure is read from counters the daemon keeps anyway (no work on the
samples path): a sampler thread turns the counters into per-second rates once
a second, ``status()`` adds them to the daemon's status reply, and
``prometheus()`` renders the same values in the Prometheus text exposition
format for the optional HTTP endpoint (``--metrics HOST:PORT``, path
``/metrics``; bind it to 127.0.0.1 or a private interface).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from . import logs
from .config import DaemonConfig
from .publisher import Publisher
from .registry import Registry

RATE_COUNTERS = ("messages", "samples", "queries", "publications", "errors")
WINDOW = 1.0


class Metrics:
    """Rates of ``registry``'s counters, and the Prometheus rendering of ``status()``.

    ``status`` is the daemon's whole status reply (the Prometheus text is
    rendered from it); ``publisher`` gives the publication lag and cycle.
    """

    def __init__(self, registry: Registry, publisher: Publisher, config: DaemonConfig,
                 status: Callable[[], dict[str, Any]], window: float = WINDOW) -> None:
        self.registry = registry
        self.publisher = publisher
        self.daemon_id = config.id
        self.mode = config.mode
        self.prefix = config.prefix
        self.address = config.metrics
        self.publish_interval = config.publish_interval
        self.window = window
        self.rates: dict[str, float] = {f"{k}_per_s": 0.0 for k in RATE_COUNTERS}
        self._status = status
        self._prev: tuple[float, dict[str, int]] = (time.monotonic(), self._counts())
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.server: ThreadingHTTPServer | None = None
        self._server_thread: threading.Thread | None = None

    # ------------------------------------------------------------------ rates
    def _counts(self) -> dict[str, int]:
        c = self.registry.counters
        return {k: int(c.get(k, 0)) for k in RATE_COUNTERS}

    def reset_window(self) -> None:
        """Start a new rate window now (the next ``tick`` measures from here)."""
        self._prev = (time.monotonic(), self._counts())

    def tick(self) -> None:
        now, counts = time.monotonic(), self._counts()
        t0, before = self._prev
        dt = now - t0
        if dt > 0:
            self.rates = {f"{k}_per_s": (counts[k] - before[k]) / dt for k in RATE_COUNTERS}
        self._prev = (now, counts)

    def _loop(self) -> None:
        while not self._stop.wait(self.window):
            self.tick()

    def start(self) -> None:
        """The sampler thread, and the HTTP endpoint when an address is configured."""
        self.reset_window()
        self._thread = threading.Thread(target=self._loop, name="frischd-metrics", daemon=True)
        self._thread.start()
        addr = self.address
        if addr:
            host, _, port = addr.rpartition(":")
            self.server = ThreadingHTTPServer((host.strip("[]"), int(port)),
                                              _handler_for(self))
            self.server.daemon_threads = True
            self._server_thread = threading.Thread(target=self.server.serve_forever,
                                                   name="frischd-metrics-http", daemon=True)
            self._server_thread.start()
            logs.log("metrics_listening", address=f"{host}:{self.server.server_address[1]}")

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.server is not None:
            self.server.shutdown()
            self.server.server_close()
            self.server = None

    # ----------------------------------------------------------------- values
    def publication_lag(self) -> float:
        """Seconds the stalest unpublished update has waited, or the last pass's lag."""
        if self.publish_interval <= 0:
            return 0.0
        now = time.time()
        pending = [now - s.last_update for s in self.registry.sessions()
                   if s.version != s.published_version and s.last_update > 0]
        return max([self.publisher.lag, *pending])

    def status(self) -> dict[str, Any]:
        """The ``metrics`` part of the daemon's status reply."""
        reg = self.registry
        return {"metrics": {
            **{k: round(v, 3) for k, v in self.rates.items()},
            "sessions": len(reg),
            "state_bytes": reg.state_bytes,
            "publication_lag_s": self.publication_lag(),
            "publish_cycle_s": self.publisher.cycle,
            "window_s": self.window,
        }}

    def prometheus(self) -> str:
        """The Prometheus text exposition format (version 0.0.4)."""
        st = self._status()
        out: list[str] = []

        def metric(name: str, kind: str, help_: str, samples: list[tuple[str, float]]) -> None:
            out.append(f"# HELP frisch_{name} {help_}")
            out.append(f"# TYPE frisch_{name} {kind}")
            for labels, value in samples:
                out.append(f"frisch_{name}{labels} {_num(value)}")

        info = (f'{{daemon="{_esc(self.daemon_id)}",mode="{self.mode}",'
                f'prefix="{_esc(self.prefix)}"}}')
        metric("info", "gauge", "Daemon identity (always 1).", [(info, 1)])
        metric("uptime_seconds", "gauge", "Seconds since the daemon started.",
               [("", st["uptime"])])
        metric("sessions", "gauge", "Sessions held by this daemon.", [("", st["sessions"])])
        metric("state_bytes", "gauge", "Estimator state of all sessions (at creation).",
               [("", self.registry.state_bytes)])
        c = st["counters"]
        for key, help_ in (("messages", "Sample messages received for owned sessions."),
                           ("samples", "Sample rows accepted."),
                           ("queries", "Queries answered (estimate and lifecycle)."),
                           ("publications", "Estimate publications."),
                           ("creates", "Sessions created (including restored)."),
                           ("deletes", "Sessions deleted."),
                           ("not_owned", "Lifecycle requests for names another daemon owns."),
                           ("errors", "Errors of every code.")):
            metric(f"{key}_total", "counter", help_, [("", c.get(key, 0))])
        codes = sorted(st["error_codes"].items())
        metric("errors_by_code_total", "counter", "Errors by machine-readable code.",
               [(f'{{code="{_esc(k)}"}}', v) for k, v in codes])
        m = st.get("metrics", {})
        for key in RATE_COUNTERS:
            metric(f"{key}_per_second", "gauge", f"{key} per second over the last window.",
                   [("", m.get(f"{key}_per_s", 0.0))])
        metric("publication_lag_seconds", "gauge",
               "Age of the stalest update not yet published (or of the last pass).",
               [("", m.get("publication_lag_s", 0.0))])
        metric("publish_cycle_seconds", "gauge", "Duration of the last publication pass.",
               [("", m.get("publish_cycle_s", 0.0))])
        snap = st.get("snapshot")
        if snap is not None:
            metric("snapshot_age_seconds", "gauge",
                   "Seconds since the last snapshot was written (NaN: none yet).",
                   [("", math.nan if snap["age"] is None else snap["age"])])
            metric("snapshots_total", "counter", "Snapshots written.", [("", snap["count"])])
            metric("snapshot_failures_total", "counter", "Snapshot writes that failed.",
                   [("", snap["failures"])])
            metric("snapshot_bytes", "gauge", "Size of the last snapshot.",
                   [("", snap["last_bytes"] or 0)])
            metric("snapshot_seconds", "gauge", "Duration of the last snapshot write.",
                   [("", snap["last_seconds"] or 0.0)])
        return "\n".join(out) + "\n"


def _num(value: float) -> str:
    if isinstance(value, float) and math.isnan(value):
        return "NaN"
    if isinstance(value, float) and math.isinf(value):
        return "+Inf" if value > 0 else "-Inf"
    return repr(float(value)) if isinstance(value, float) else str(int(value))


def _esc(text: str) -> str:
    return text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


def _handler_for(metrics: Metrics) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 (http.server's name)
            if self.path.split("?")[0] not in ("/metrics", "/"):
                self.send_error(404)
                return
            try:
                body = metrics.prometheus().encode()
            except Exception as exc:
                logs.log("metrics_failed", "error", code="internal", message=repr(exc))
                self.send_error(500)
                return
            self.send_response(200)
            self.send_header("Content-Type", "text/plain; version=0.0.4; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
            pass

    return Handler
