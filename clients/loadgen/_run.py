"""``frisch loadgen``: drive a daemon and report what sizing a deployment needs.

Phases (each bounded in count and time, loopback only):

1. daemon: the one at ``--connect``, or a fresh ``frischd`` (``--spawn-daemon``);
2. create ``--sessions`` sessions of ``--kind`` (pipelined create queries,
   timed: sessions/s, RSS before and after);
3. unless ``--create-only``: ``--publishers`` processes publish
   sequence-numbered batches of ``--rows`` rows of the kind's synthetic data
   with ``CongestionControl.BLOCK`` for ``--duration`` seconds at ``--rate``
   messages/s in total (0: as fast as possible), while one process queries
   at ``--query-rate`` and ``--watchers`` subscribers receive the estimate
   publications;
4. drain: poll the sessions' ``@stats`` until the daemon has accounted for
   every row sent (accepted + rejected + duplicates): ``lost = sent -
   accounted``, exactly 0 when nothing was dropped;
5. ``--baseline``: the identical publishing pattern against a count-only
   zenoh subscriber in another process; ``ratio`` = service / raw;
6. delete the sessions (a running daemon, unless ``--keep``), stop what it started.
"""

from __future__ import annotations

import argparse
import os
import time
import uuid
from typing import Any

from frisch import wire
from frisch.clients import Client, FrischError

from ._args import validate
from ._baseline import Baseline
from ._daemon import SpawnedDaemon, connect, find_pid
from ._publisher import make_data, publisher_main, ring_rows
from ._query import query_main
from ._results import (
    Reading,
    count_accounted,
    drain_figures,
    held_figures,
    ingest_figures,
    publish_figures,
    query_figures,
    query_ratio,
)
from ._setup import LoadgenError, assign, pipelined, resolve_config, session_names
from ._stats import (
    CpuMeter,
    ProcProbe,
    Progress,
    fmt_si,
    latency_summary,
    load_average,
    match_update_latency,
)
from ._watch import Watchers
from ._workers import Pool

READING_INTERVAL = 0.5          # seconds between readings of the daemon's counters


# ===================================================================== the run
class LoadGen:
    """One run of the phases above; ``run()`` returns the result fields (``--json`` output).

    ``args`` are the parsed ``frisch loadgen`` flags (:func:`add_arguments`),
    ``overrides`` the ``--set`` config values over the kind's example config.
    """

    def __init__(self, args: argparse.Namespace,
                 overrides: dict[str, Any] | None = None) -> None:
        self.a = args
        self.overrides = dict(overrides or {})
        self.run_id = uuid.uuid4().hex[:8]
        self.name_prefix = args.name_prefix or f"loadgen/{self.run_id}"
        wire.check_name(self.name_prefix)
        self.progress = Progress(enabled=not args.json)
        self.daemon: SpawnedDaemon | None = None
        self.client: Client | None = None
        self.endpoint = args.connect
        # --zenoh-config: the config a secured running daemon needs (not for a spawned one)
        self.zconf = None if args.spawn_daemon else (getattr(args, "zenoh_config", None) or None)
        self.probe: ProcProbe | None = None
        self.out: dict[str, Any] = {}
        self.names: list[str] = []

    # ------------------------------------------------------------ lifecycle
    def run(self) -> dict[str, Any]:
        a = self.a
        validate(a)
        self.config = resolve_config(a.kind, self.overrides)
        self.out = self._skeleton()
        created = False
        self.baseline: Baseline | None = None
        try:
            self._start_daemon()
            self._create_sessions()
            created = True
            if not a.create_only:
                if a.baseline:
                    self.baseline = Baseline(a, self._publisher_specs, self._query_spec)
                self._load_phase()
                if self.baseline is not None:
                    if self.baseline.query_spec is not None:
                        self.baseline.serve(self._capture_replies())
                    self.out.update(self.baseline.run(
                        self.progress, self._tick,
                        self.out.get("accounted_messages_per_s") or 0.0))
                    self.out.update(query_ratio(self.out))
        finally:
            self.progress.finish()
            if self.baseline is not None:
                self.baseline.close()
            self._cleanup(created)
        self.out["load_average_after"] = load_average()
        return self.out


    def _skeleton(self) -> dict[str, Any]:
        a = self.a
        empty = latency_summary([])
        return {
            "v": 1, "run_id": self.run_id, "kind": a.kind, "config": self.config,
            "sessions": a.sessions, "rows": a.rows, "rate": a.rate, "duration": a.duration,
            "publishers": a.publishers, "query_rate": a.query_rate,
            "query_target": a.query_target, "query_max_age": a.query_max_age,
            "query_bundle": bool(a.query_bundle), "query_connect": a.query_connect,
            "watchers": a.watchers,
            "spawn_daemon": bool(a.spawn_daemon), "create_only": bool(a.create_only),
            "name_prefix": self.name_prefix, "cpu_count": os.cpu_count(),
            "load_average_before": load_average(),
            "messages_per_s": None, "samples_per_s": None, "sent_messages": 0,
            "sent_samples": 0, "accounted_samples": 0, "accounted_samples_per_s": None,
            "lost": 0, "query_latency_ms": dict(empty), "query_service_ms": dict(empty),
            "update_latency_ms": dict(empty),
            "held_samples_per_s": None, "held_messages_per_s": None, "held_fraction": None,
            "daemon_cpu_percent": None, "daemon_rss_mb": None,
        }

    def _start_daemon(self) -> None:
        a = self.a
        if a.spawn_daemon:
            self.progress.note("spawning frischd ...")
            self.daemon = SpawnedDaemon(prefix=a.prefix, publish_interval=a.publish_interval,
                                        extra_args=a.daemon_arg)
            self.endpoint = self.daemon.endpoint
            self.client = self.daemon.connect(a.timeout)
            status = self.daemon.wait_ready(self.client)
            pid, how = self.daemon.pid, "spawned"
        else:
            self.client = connect(self.endpoint, a.prefix, a.timeout, wait=2.0,
                                  config_file=self.zconf)
            daemons = self.client.status()
            if not daemons:
                raise LoadgenError(f"no daemon answered at {self.endpoint} (prefix "
                                   f"{a.prefix!r}); start one or use --spawn-daemon")
            status = daemons[0]
            pid, how = find_pid(status) if len(daemons) == 1 else (
                None, f"{len(daemons)} daemons answered; CPU and RSS need exactly one")
        self.probe = ProcProbe(pid) if pid is not None else None
        self.out.update(endpoint=self.endpoint, daemon_id=status.get("id"), daemon_pid=pid,
                        daemon_pid_source=how)
        self.daemon_id = status.get("id")

    def _rss(self) -> dict[str, float | None]:
        return self.probe.memory_mb() if self.probe else {"rss": None, "hwm": None}

    # ------------------------------------------------------------ create
    def _create_sessions(self) -> None:
        a = self.a
        assert self.client is not None
        self.names = session_names(self.name_prefix, a.sessions)
        rss0 = self._rss()["rss"]
        body = {"v": wire.VERSION, "kind": a.kind, "config": self.config}
        payload = wire.encode(body)
        items = [(wire.channel_key(a.prefix, n, "create"), payload) for n in self.names]
        self.progress.note(f"creating {a.sessions} {a.kind} sessions under "
                           f"{self.name_prefix} ...")
        ok, errors, secs = pipelined(self.client, items, window=a.create_window,
                                     timeout=a.timeout)
        # one reply per daemon that holds the name: active-active replicas answer twice
        created = {r.get("name") for r in ok} & set(self.names)
        if errors or len(created) != len(items):
            raise LoadgenError(f"creating sessions: {len(created)}/{len(items)} created; first "
                               f"error: {errors[0] if errors else 'missing replies'}")
        self.config = ok[0].get("config", self.config)      # normalised by the daemon
        rss1 = self._rss()["rss"]
        self.out.update(
            config=self.config, create_seconds=secs, create_sessions_per_s=len(items) / secs,
            create_replies=len(ok),
            daemon_rss_before_create_mb=rss0, daemon_rss_after_create_mb=rss1,
            daemon_rss_per_session_kb=None if rss0 is None or rss1 is None else
            (rss1 - rss0) * 1024.0 / len(items))
        if a.create_only:
            self.out["daemon_rss_mb"] = rss1

    # ------------------------------------------------------------ load
    def _publisher_specs(self, endpoint: str, tag: str) -> list[dict[str, Any]]:
        a = self.a
        groups = assign(self.names, a.publishers)
        per_rate = a.rate / a.publishers
        per_max = max(1, -(-a.max_messages // a.publishers))
        return [{
            "endpoint": endpoint, "prefix": a.prefix, "names": names,
            "zenoh_config": self.zconf if endpoint == self.endpoint else None,
            "pub_id": f"lg-{self.run_id}-{tag}{k}", "kind": a.kind, "config": self.config,
            "rows": a.rows, "rate": per_rate, "max_messages": per_max, "seed": a.seed + k,
            # made here, so that workers need not import the estimators (seconds each)
            "data": make_data(a.kind, self.config, ring_rows(a.rows), a.seed + k),
        } for k, names in enumerate(groups)]

    def _query_spec(self, endpoint: str) -> dict[str, Any] | None:
        a = self.a
        if a.query_rate <= 0:
            return None
        target = self.names[0] if a.query_target == "one" else f"{self.name_prefix}/**"
        return {
            "endpoint": endpoint, "zenoh_config": self.zconf if endpoint == self.endpoint else None,
            "key": wire.channel_key(a.prefix, target, "estimate"),
            "expected": 1 if a.query_target == "one" else len(self.names),
            "rate": a.query_rate, "timeout": a.timeout,
            "bundle": bool(a.query_bundle),
            "parameters": ";".join(p for p in ("bundle" if a.query_bundle else "",
                                               f"max_age={a.query_max_age:g}"
                                               if a.query_max_age else "") if p)}

    def _capture_replies(self) -> list[tuple[str, bytes]]:
        """The daemon's replies to the run's query, as bytes, for the raw queryable."""
        assert self.client is not None
        spec = self._query_spec(self.endpoint)
        assert spec is not None
        out: list[tuple[str, bytes]] = []
        selector = f"{spec['key']}?{spec['parameters']}" if spec["parameters"] else spec["key"]
        for reply in self.client.z.get(selector, timeout=max(self.a.timeout, 10.0)):
            if reply.ok is not None:
                out.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
        return out

    def _tick(self, pool: Pool, t0: float, what: str, n_pub: int) -> None:
        now = time.monotonic()
        sent = sum(pool.progress[i] for i in range(n_pub))
        queries = sum(pool.progress[i] for i in range(n_pub, len(pool.workers)))
        el = max(now - t0, 1e-9)
        text = (f"{what} {min(el, self.a.duration):5.1f}/{self.a.duration:.1f}s  "
                f"{fmt_si(sent)} msg  {fmt_si(sent / el)} msg/s  {fmt_si(sent / el * self.a.rows)}"
                f" samples/s")
        if queries:
            text += f"  {queries} queries"
        self.progress.update(el / self.a.duration, text)
        if what == "load" and now - self._last_reading >= READING_INTERVAL:
            self._read_status()

    def _read_status(self) -> None:
        """One reading of the daemon's counters for the held rate (see ``held_figures``)."""
        self._last_reading = time.monotonic()
        c = self._ingest_counters()
        if c is not None:
            self.readings.append((time.monotonic(), int(c.get("samples", 0)),
                                  int(c.get("messages", 0)), int(c.get("backpressure_waits", 0))))

    def _load_phase(self) -> None:
        a = self.a
        assert self.client is not None
        specs = self._publisher_specs(self.endpoint, "p")
        pub_ids = {s["pub_id"] for s in specs}
        watchers = None
        if a.watchers:
            watchers = Watchers(a.watchers, self.endpoint,
                                wire.channel_key(a.prefix, f"{self.name_prefix}/**", "estimate"),
                                pub_ids, self.zconf)
        n_workers = len(specs) + (1 if a.query_rate > 0 else 0)
        with Pool(n_workers) as pool:
            try:
                self.progress.note(f"starting {len(specs)} publisher process(es) ...")
                pubs = [pool.start(f"publisher-{k}", publisher_main, s)
                        for k, s in enumerate(specs)]
                query = None
                spec = self._query_spec(a.query_connect or self.endpoint)
                if spec is not None:
                    query = pool.start("querier", query_main, spec)
                if self.baseline is not None:
                    self.baseline.start_publishers()
                pool.ready(timeout=120.0)
                unmatched = sum(w.info.get("unmatched", 0) for w in pubs if w.info)
                if unmatched:
                    raise LoadgenError(f"{unmatched} publishers never matched the daemon's "
                                       "samples subscriber")
                t0 = time.monotonic() + 0.2
                deadline = t0 + a.duration
                meter = CpuMeter(self.probe)
                pool.go(t0, deadline)
                time.sleep(max(0.0, t0 - time.monotonic()))
                meter.start()
                self.readings: list[Reading] = []
                self._last_reading = 0.0
                ingest0 = self._ingest_counters()
                pool.collect(pubs, timeout=a.duration + 60.0,
                             tick=lambda: self._tick(pool, t0, "load", len(pubs)))
                self.progress.finish()
                self._read_status()
                self.out.update(held_figures(self.readings, t0, a.duration, a.rate))
                self.expected, self.records, figures = publish_figures(
                    [w.result for w in pubs if w.result], t0, a.rows)
                self.out.update(figures)
                self._drain(t0)
                self.out["daemon_cpu_percent"] = meter.stop()
                self.out.update(ingest_figures(ingest0, self._ingest_counters()))
                mem = self._rss()
                self.out["daemon_rss_mb"] = mem["rss"]
                self.out["daemon_rss_peak_mb"] = mem["hwm"]
                if query is not None:
                    pool.collect([query], timeout=a.timeout + 30.0)
                    self.out.update(query_figures(query.result or {}, self.a.duration))
                if watchers is not None:
                    self._update_figures(watchers, [w.result for w in pubs if w.result])
            finally:
                if watchers is not None:
                    watchers.close()

    def _ingest_counters(self) -> dict[str, Any] | None:
        """The daemon's ingest counters from its status, when it reports them."""
        assert self.client is not None
        try:
            for st in self.client.request(wire.daemon_key(self.a.prefix, str(self.daemon_id),
                                                          "status"), timeout=self.a.timeout):
                if isinstance(st.get("ingest"), dict):
                    return {"messages": st["counters"]["messages"],
                            "samples": st["counters"].get("samples", 0), **st["ingest"]}
        except (FrischError, KeyError, TypeError):
            pass
        return None

    def _stats(self) -> dict[str, dict[str, Any]]:
        assert self.client is not None
        key = wire.channel_key(self.a.prefix, f"{self.name_prefix}/**", "stats")
        return {r["name"]: r for r in self.client.request(key, timeout=max(self.a.timeout, 10.0))}

    def _drain(self, t0: float) -> None:
        """Poll the sessions' counters until every row sent is accounted for (bounded)."""
        a = self.a
        sent = self.out["sent_samples"]
        deadline = time.monotonic() + a.drain_timeout
        last_change = time.monotonic()
        accounted, prev, delay = 0, -1, 0.005
        stats: dict[str, dict[str, Any]] = {}
        while True:
            try:
                stats = self._stats()
            except FrischError:
                stats = {}
            accounted = count_accounted(self.expected, stats)
            now = time.monotonic()
            self.progress.update(accounted / max(sent, 1),
                                 f"drain  {fmt_si(accounted)}/{fmt_si(sent)} samples accounted")
            if accounted >= sent:
                break
            if accounted != prev:
                prev, last_change = accounted, now
            if now > deadline or now - last_change > a.drain_idle:
                break
            time.sleep(delay)
            delay = min(delay * 1.5, 0.02)
        t_drained = time.monotonic()
        self.progress.finish()
        self.out.update(drain_figures(stats, sent, accounted, t0, t_drained, a.rows,
                                      self.out["publish_seconds"]))

    def _update_figures(self, watchers: Watchers, results: list[dict[str, Any]]) -> None:
        # the daemon publishes a session's estimate within its publish interval of the last
        # row: wait (bounded) until the watcher has seen every session's final position
        deadline = time.monotonic() + self.a.final_wait
        while time.monotonic() < deadline:
            latest = watchers.latest()
            if all(latest.get(k, -1) >= n for k, n in self.expected.items()):
                break
            time.sleep(0.05)
        lat, unmatched = match_update_latency(self.records, watchers.positions())
        self.out.update(update_latency_ms=latency_summary(lat),
                        update_latency_unmatched=unmatched,
                        estimate_publications_received=sum(watchers.counts))

    # ------------------------------------------------------------ cleanup
    def _cleanup(self, created: bool) -> None:
        a = self.a
        try:
            if created and self.client is not None and self.daemon is None and not a.keep:
                items = [(wire.channel_key(a.prefix, n, "delete"),
                          wire.encode({"v": wire.VERSION})) for n in self.names]
                pipelined(self.client, items, window=a.create_window, timeout=a.timeout)
        finally:
            if self.client is not None:
                self.client.close()
            if self.daemon is not None:
                self.daemon.stop()
