"""Metrics: rates on the status key, and a Prometheus endpoint through ``prometheus_client``.

Every figure is read from counters the daemon keeps anyway (no work on the
samples path): a sampler thread turns the counters into per-second rates once
a second, ``status()`` adds them to the daemon's status reply, and the
Prometheus endpoint (``--metrics HOST:PORT``, path ``/metrics``, IPv4 or IPv6:
``127.0.0.1:9464``, ``[::1]:9464``; bind it to loopback or a private
interface) renders the same values at scrape time.

Each daemon has its own :class:`prometheus_client.CollectorRegistry` (several
daemons can run in one process) holding:

* :class:`DaemonCollector`, a custom collector over the daemon's status
  (counters, rates, ingest figures, snapshots, identity and version);
* prometheus_client's ``ProcessCollector`` (``process_*``: CPU, memory, fds);
* two histograms, query latency by channel and ingest-pass latency, fed by
  :meth:`Metrics.observe_query` / :meth:`Metrics.observe_ingest_pass`;
* with ``--metrics-estimates KEYEXPR``, :class:`EstimateCollector`: the
  estimate values of the matching sessions as ``frisch_estimate`` gauges,
  at most ``metrics_estimates_limit`` series.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from prometheus_client import CollectorRegistry, Histogram, ProcessCollector, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

from . import logs
from .config import DaemonConfig
from .estimate_gauges import EstimateCollector
from .publisher import Publisher
from .registry import Registry

RATE_COUNTERS = ("messages", "samples", "queries", "publications", "errors")
WINDOW = 1.0
CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"
# seconds; a query answered from the cache takes ~0.1 ms, a solve up to the budget
QUERY_BUCKETS = (0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1,
                 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
INGEST_BUCKETS = (0.00005, 0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05,
                  0.1, 0.25, 0.5, 1.0, 2.5, 5.0)
COUNTERS_HELP = (("messages", "Sample messages received for owned sessions."),
                 ("samples", "Sample rows accepted."),
                 ("queries", "Queries answered (estimate and lifecycle)."),
                 ("publications", "Estimate publications."),
                 ("creates", "Sessions created (including restored)."),
                 ("deletes", "Sessions deleted."),
                 ("not_owned", "Lifecycle requests for names another daemon owns."),
                 ("errors", "Errors of every code."))
# the status's ``ingest`` figures: counters (monotonic) vs gauges
INGEST_COUNTERS = {"backpressure_waits": "Ingest passes that left samples waiting in "
                                         "zenoh's channel (back-pressure).",
                   "passes": "Ingest worker passes.",
                   "busy_seconds": "Seconds the ingest worker spent applying samples.",
                   "run_messages": "Samples messages decoded as one publisher's consecutive "
                                   "run (the fast path)."}

# the status's ``queries`` figures (with inline_queries): who answered @estimate queries
QUERY_COUNTERS = {"inline": "@estimate queries answered by a loop at its pause.",
                  "threaded": "@estimate queries answered by the query inbox's own thread."}


class Metrics:
    """Rates of ``registry``'s counters, and the Prometheus registry of one daemon.

    ``status`` is the daemon's whole status reply (the Prometheus collector
    reads it at scrape time); ``publisher`` gives the publication lag and cycle.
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
        # the Prometheus side: one private registry per daemon
        self.prom = CollectorRegistry(auto_describe=True)
        self.prom.register(DaemonCollector(self))
        ProcessCollector(registry=self.prom)
        self.query_seconds = Histogram(
            "frisch_query_seconds", "Time to answer a query, by channel (estimate, create, "
            "delete, reset, config, stats, status).", ["channel"], buckets=QUERY_BUCKETS,
            registry=self.prom)
        self.ingest_pass_seconds = Histogram(
            "frisch_ingest_pass_seconds", "Time of one ingest worker pass (decode, validate, "
            "update every session of the pass).", buckets=INGEST_BUCKETS, registry=self.prom)
        self.estimates: EstimateCollector | None = None
        if config.metrics_estimates:
            self.estimates = EstimateCollector(registry, config)
            self.prom.register(self.estimates)

    # --------------------------------------------------------- instrumentation
    def observe_query(self, channel: str, seconds: float) -> None:
        """One query of ``channel`` answered in ``seconds`` (latency histogram)."""
        self.query_seconds.labels(channel).observe(seconds)

    def observe_ingest_pass(self, seconds: float) -> None:
        """One ingest pass took ``seconds`` (latency histogram)."""
        self.ingest_pass_seconds.observe(seconds)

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
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="frischd-metrics", daemon=True)
        self._thread.start()
        if self.address:
            host, port = split_address(self.address)
            self.server = _server_for(host, port, _handler_for(self))
            self._server_thread = threading.Thread(target=self.server.serve_forever,
                                                   name="frischd-metrics-http", daemon=True)
            self._server_thread.start()
            shown = f"[{host}]" if ":" in host else host
            logs.log("metrics_listening", address=f"{shown}:{self.server.server_address[1]}")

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
        out = {
            **{k: round(v, 3) for k, v in self.rates.items()},
            "sessions": len(reg),
            "state_bytes": reg.state_bytes,
            "publication_lag_s": self.publication_lag(),
            "publish_cycle_s": self.publisher.cycle,
            "window_s": self.window,
        }
        if self.estimates is not None:
            out["estimate_series"] = self.estimates.series
            out["estimate_series_dropped"] = self.estimates.dropped
        return {"metrics": out}

    def prometheus(self) -> str:
        """The Prometheus text exposition format (version 0.0.4) of this daemon's registry."""
        return generate_latest(self.prom).decode()


# ------------------------------------------------------------------ collectors
class DaemonCollector(Collector):
    """The daemon's status as Prometheus families, read at scrape time."""

    def __init__(self, metrics: Metrics) -> None:
        self.m = metrics

    def describe(self) -> list[Metric]:
        return []          # families depend on the status (snapshots on or off)

    def collect(self) -> Iterator[Metric]:
        m = self.m
        st = m._status()
        info = GaugeMetricFamily("frisch_info", "Daemon identity (always 1).",
                                 labels=["daemon", "mode", "prefix"])
        info.add_metric([m.daemon_id, m.mode, m.prefix], 1)
        yield info
        build = GaugeMetricFamily("frisch_build_info",
                                  "Versions and zenoh id of the daemon (always 1).",
                                  labels=["daemon", "version", "wire", "zenoh_id",
                                          "zenoh_version"])
        build.add_metric([m.daemon_id, str(st.get("version", "")), str(st.get("v", "")),
                          str(st.get("zenoh_id") or ""), str(st.get("zenoh_version", ""))], 1)
        yield build
        yield _gauge("frisch_uptime_seconds", "Seconds since the daemon started.",
                     st["uptime"])
        yield _gauge("frisch_sessions", "Sessions held by this daemon.", st["sessions"])
        yield _gauge("frisch_state_bytes", "Estimator state of all sessions (at creation).",
                     m.registry.state_bytes)
        c = st["counters"]
        for key, help_ in COUNTERS_HELP:
            yield CounterMetricFamily(f"frisch_{key}", help_, value=c.get(key, 0))
        by_code = CounterMetricFamily("frisch_errors_by_code",
                                      "Errors by machine-readable code.", labels=["code"])
        for code, count in sorted(st["error_codes"].items()):
            by_code.add_metric([code], count)
        yield by_code
        rates = st.get("metrics", {})
        for key in RATE_COUNTERS:
            yield _gauge(f"frisch_{key}_per_second", f"{key} per second over the last window.",
                         rates.get(f"{key}_per_s", 0.0))
        yield _gauge("frisch_publication_lag_seconds",
                     "Age of the stalest update not yet published (or of the last pass).",
                     rates.get("publication_lag_s", 0.0))
        yield _gauge("frisch_publish_cycle_seconds", "Duration of the last publication pass.",
                     rates.get("publish_cycle_s", 0.0))
        for key, value in (st.get("ingest") or {}).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            if key in INGEST_COUNTERS:
                yield CounterMetricFamily(f"frisch_ingest_{key}", INGEST_COUNTERS[key],
                                          value=value)
            else:
                yield _gauge(f"frisch_ingest_{key}", f"Ingest figure {key} of the status.",
                             value)
        answered = st.get("queries") or {}
        for key, text in QUERY_COUNTERS.items():
            if key in answered:
                yield CounterMetricFamily(f"frisch_queries_{key}", text, value=answered[key])
        memory = st.get("memory") or {}
        if memory.get("available"):
            yield CounterMetricFamily("frisch_memory_trims", "malloc_trim(0) calls (glibc).",
                                      value=memory["trims"])
            yield CounterMetricFamily("frisch_memory_trim_seconds",
                                      "Seconds spent in malloc_trim(0).",
                                      value=memory["trim_seconds"])
        snap = st.get("snapshot")
        if snap is not None:
            yield _gauge("frisch_snapshot_age_seconds",
                         "Seconds since the last snapshot was written (NaN: none yet).",
                         math.nan if snap["age"] is None else snap["age"])
            yield CounterMetricFamily("frisch_snapshots", "Snapshots written.",
                                      value=snap["count"])
            yield CounterMetricFamily("frisch_snapshot_failures",
                                      "Snapshot writes that failed.", value=snap["failures"])
            yield _gauge("frisch_snapshot_bytes", "Size of the last snapshot.",
                         snap["last_bytes"] or 0)
            yield _gauge("frisch_snapshot_seconds", "Duration of the last snapshot write.",
                         snap["last_seconds"] or 0.0)

def _gauge(name: str, help_: str, value: float) -> GaugeMetricFamily:
    return GaugeMetricFamily(name, help_, value=value)


# ------------------------------------------------------------------ HTTP server
def split_address(address: str) -> tuple[str, int]:
    """``HOST:PORT`` or ``[IPv6]:PORT`` -> ``(host, port)``.

    >>> split_address("127.0.0.1:9464"), split_address("[::1]:9464")
    (('127.0.0.1', 9464), ('::1', 9464))
    """
    host, _, port = address.rpartition(":")
    return host.strip("[]"), int(port)


def _server_for(host: str, port: int, handler: type[BaseHTTPRequestHandler]
                ) -> ThreadingHTTPServer:
    """A threading HTTP server bound to ``host`` in its own address family (IPv4 or IPv6)."""
    infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM,
                               flags=socket.AI_PASSIVE)
    family, _, _, _, sockaddr = infos[0]

    class Server(ThreadingHTTPServer):
        address_family = family
        daemon_threads = True

    return Server(sockaddr[:2], handler)


def _handler_for(metrics: Metrics) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 (http.server's name)
            if self.path.split("?")[0] not in ("/metrics", "/"):
                self.send_error(404)
                return
            try:
                body = generate_latest(metrics.prom)
            except Exception as exc:
                logs.log("metrics_failed", "error", code="internal", message=repr(exc))
                self.send_error(500)
                return
            self.send_response(200)
            self.send_header("Content-Type", CONTENT_TYPE)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
            pass

    return Handler
