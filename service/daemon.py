"""frischd: many named estimator sessions behind one zenoh session.

Data flow: publisher -> zenoh -> the one wildcard samples subscriber (a
bounded channel in Rust) -> the ingest worker (decode, validate, group, one
update per session per pass) -> throttled publication by the publisher
thread. Queries read a consistent copy of the estimate under the session
lock. The parts, each in its own module and each handed what it needs:

=================  =========================================================
``registry``       the sessions, limits, counters (:mod:`.registry`)
``snapshots``      restore on start, periodic / on request / final writes
``ingest``         the samples subscriber and worker (:mod:`.ingest`)
``queries``        the queryables (:mod:`.queries`)
``publisher``      estimate publications (:mod:`.publisher`)
``metrics``        rates and the Prometheus endpoint (:mod:`.metrics`)
``memory``         freed heap pages handed back to the kernel (:mod:`.memory`)
=================  =========================================================

:meth:`Daemon.start` and :meth:`Daemon.stop` are the one place that decides
the order in which they start and stop.
"""

from __future__ import annotations

import gc
import os
import socket
import sys
import time
from typing import Any

import zenoh

import frisch
from frisch import wire

from . import logs
from .config import DaemonConfig
from .handoff import Handoff
from .ingest import IngestWorker
from .memory import Trimmer
from .metrics import Metrics
from .publisher import Publisher
from .queries import Queries
from .registry import Registry
from .snapshot import Snapshotter


def _zenoh_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("eclipse-zenoh")
    except PackageNotFoundError:
        return "unknown"


ZENOH_VERSION = _zenoh_version()
GC_YOUNG = 20_000      # allocations between young-generation collections (CPython: 700)


class Daemon:
    """The daemon's parts and their start/stop order. ``start()``, then ``stop()``.

    Without ``start()`` the parts work without a network (tests use
    ``daemon.registry``, ``daemon.ingest.process``, ``daemon.queries.on_*``).
    """

    def __init__(self, config: DaemonConfig) -> None:
        config.validate()
        self.cfg = config
        self.started = time.time()
        self.registry = Registry(config.prefix, config.owns, config.limits,
                                 history=config.history)
        self.snapshots = Snapshotter(self.registry, config) if config.snapshot else None
        # the query handlers in flight, for the loops that decide when to yield the GIL
        handoff = Handoff()
        self.publisher = Publisher(self.registry, config, handoff)
        self.ingest = IngestWorker(self.registry, config.limits,
                                   observe_pass=self._observe_ingest_pass,
                                   after_pass=self.publisher.publish_changed,
                                   stack=config.stacked_updates, handoff=handoff)
        self.queries = Queries(self.registry, config, status=self.status,
                               observe=self._observe_query, handoff=handoff)
        self.metrics = Metrics(self.registry, self.publisher, config, status=self.status)
        self.memory = Trimmer(config.malloc_trim_interval)
        self.zsession: zenoh.Session | None = None
        self.zenoh_id: str | None = None
        self._token: Any = None
        self._running = False
        self._stopped = False

    # the latency histograms: the parts report their timings, the metrics keep them
    def _observe_query(self, channel: str, seconds: float) -> None:
        self.metrics.observe_query(channel, seconds)

    def _observe_ingest_pass(self, seconds: float) -> None:
        self.metrics.observe_ingest_pass(seconds)

    # ================================================================ lifecycle
    def start(self) -> Daemon:
        """Start every part, in order; on a failure, stop what started and raise."""
        cfg = self.cfg
        logs.set_level(cfg.log_level)
        if cfg.switch_interval > 0:
            # Queries wait for the GIL while the ingest worker runs; CPython's 5 ms
            # default showed as query p99 of 5-9 ms under load (0.5 ms: ~2 ms).
            sys.setswitchinterval(cfg.switch_interval)
        # 1. the sessions of the last snapshot, before anything can reach them (an
        #    unreadable file raises here: no zenoh session is open yet)
        #    The snapshot path is this daemon's alone while it runs (a lock file next
        #    to it): a second daemon on the same path raises SnapshotLocked here.
        if self.snapshots is not None:
            self.snapshots.lock()
            try:
                self.snapshots.restore()
            except BaseException:
                self.snapshots.unlock()
                self._stopped = True
                raise
        # What exists now (modules of numpy, scipy, zenoh; restored sessions) lives as
        # long as the daemon: moved out of the cyclic GC's scans. Its full collections
        # scanned them all and paused every thread for up to 38 ms, several times a
        # second under ingest (the queries' p99). And a pass allocates ~10^4 short-lived
        # tuples and lists: a young-generation collection every GC_YOUNG allocations,
        # not CPython's 700, makes the older generations' scans 30x rarer.
        gc.collect()
        gc.freeze()
        gc.set_threshold(GC_YOUNG, *gc.get_threshold()[1:])
        try:
            # 2. the zenoh session
            z = self.zsession = zenoh.open(cfg.zenoh_config())
            self.zenoh_id = str(z.info.zid())
            # 3. samples: the subscriber and the ingest worker
            self.ingest.start(z)
            # 4. the queryables (estimate, lifecycle, stats, status)
            self.queries.declare(z)
            # 5. estimate publications
            self.publisher.start(z)
            # 6. liveliness: announced once everything above answers
            self._token = z.liveliness().declare_token(wire.daemon_key(cfg.prefix, cfg.id,
                                                                       "alive"))
            # 7. metrics: the rate sampler and the optional HTTP endpoint; the heap trims
            self.metrics.start()
            self.memory.start()
            # 8. snapshots: the snapshot queryable and the periodic timer
            if self.snapshots is not None:
                self.snapshots.start(z)
        except BaseException:
            self._stop_parts()
            if self.snapshots is not None:
                self.snapshots.unlock()
            self._stopped = True
            raise
        self._running = True
        logs.log("daemon_started", id=cfg.id, mode=cfg.mode, listen=",".join(cfg.listen),
                 connect=",".join(cfg.connect), prefix=cfg.prefix, owns=",".join(cfg.owns),
                 version=frisch.__version__, zenoh_id=self.zenoh_id)
        return self

    def stop(self) -> None:
        """Stop every part in the reverse order of :meth:`start`, then the final snapshot.

        The final snapshot comes after the ingest worker applied every queued
        message, so it holds every row that was acknowledged.
        """
        if self._stopped:
            return
        self._stopped = True
        self._stop_parts()
        # 1. the final snapshot (only after a complete start: a failed restore must
        #    never be answered by writing an empty file over the old one)
        if self._running and self.snapshots is not None:
            try:
                self.snapshots.write("stop")
            except Exception as exc:      # counted and logged by write()
                logs.log("stop_failed", "error", part="snapshot", message=str(exc))
        if self.snapshots is not None:
            self.snapshots.unlock()
        self._running = False
        logs.log("daemon_stopped", id=self.cfg.id)

    def _stop_parts(self) -> None:
        """Steps 8 to 2 of :meth:`start`, undone; each one is a no-op if never started."""
        steps = [
            ("snapshot", self.snapshots.stop if self.snapshots is not None else None),
            ("memory", self.memory.stop),
            ("metrics", self.metrics.stop),
            ("liveliness", self._undeclare_token),
            ("publisher", self.publisher.stop),
            ("queries", self.queries.undeclare),
            ("ingest", self.ingest.stop),
            ("zenoh", self._close_zenoh),
        ]
        for part, step in steps:
            if step is None:
                continue
            try:
                step()
            except Exception as exc:  # a failing part must not keep the daemon up
                logs.log("stop_failed", "error", part=part, message=str(exc))

    def _undeclare_token(self) -> None:
        if self._token is not None:
            token, self._token = self._token, None
            token.undeclare()

    def _close_zenoh(self) -> None:
        if self.zsession is not None:
            z, self.zsession = self.zsession, None
            z.close()

    def __enter__(self) -> Daemon:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # ================================================================ status
    def status(self) -> dict[str, Any]:
        """The ``@daemon/<id>/status`` reply: identity, counters, limits and each part's."""
        cfg = self.cfg
        reg = self.registry
        now = time.time()
        out = {
            "v": wire.VERSION, "id": cfg.id, "version": frisch.__version__,
            "zenoh_id": self.zenoh_id, "zenoh_version": ZENOH_VERSION,
            "mode": cfg.mode, "prefix": cfg.prefix,
            "owns": list(cfg.owns), "uptime": now - self.started, "sessions": len(reg),
            "pid": os.getpid(), "host": socket.gethostname(),
            "counters": dict(reg.counters), "error_codes": dict(reg.error_codes),
            "limits": cfg.to_dict()["limits"], "time": now,
        }
        parts = [self.ingest.status, self.queries.status, self.metrics.status,
                 self.memory.status]
        if self.snapshots is not None:
            parts.append(self.snapshots.status)
        for part in parts:
            try:
                out.update(part())
            except Exception as exc:
                logs.log("status_extra_failed", "error", message=repr(exc))
        return out
