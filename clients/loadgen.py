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
import json
import math
import os
import sys
import time
import uuid
from collections import deque
from typing import Any

import numpy as np

import wire

from .client import Client, FrischError
from .loadgen_daemon import SpawnedDaemon, connect, find_pid, free_port
from .loadgen_publisher import make_data, publisher_main, ring_rows
from .loadgen_query import query_main
from .loadgen_sink import sink_main
from .loadgen_stats import (
    CpuMeter,
    ProcProbe,
    Progress,
    fmt_si,
    latency_summary,
    load_average,
    match_update_latency,
)
from .loadgen_workers import Pool, WorkerError
from .table import render

MAX_DURATION = 3600.0
MAX_SESSIONS = 100_000
MAX_PUBLISHERS = 64            # = the daemon's default max_publishers_per_session
MAX_WATCHERS = 256
MAX_ARRIVALS = 2_000_000       # estimate publications kept for the update latency
LATENCY_KEYS = ("p50", "p90", "p99", "p999", "max")


class LoadgenError(RuntimeError):
    pass


# ===================================================================== helpers
def pipelined(client: Client, items: list[tuple[str, bytes | None]], *, window: int,
              timeout: float) -> tuple[list[dict[str, Any]], list[str], float]:
    """Send queries with up to ``window`` outstanding; -> (ok replies, errors, seconds)."""
    import zenoh

    z = client.z
    pending: deque = deque()
    ok: list[dict[str, Any]] = []
    errors: list[str] = []

    def finish(handler: Any) -> None:
        got = False
        for reply in handler:
            got = True
            if reply.ok is not None:
                ok.append(wire.decode(reply.ok.payload.to_bytes()))
            else:
                code, message = wire.decode_error(reply.err.payload.to_bytes())
                errors.append(f"{code}: {message}")
        if not got:
            errors.append("no_reply: no daemon answered")

    t0 = time.perf_counter()
    for key, payload in items:
        if len(pending) >= window:
            finish(pending.popleft())
        pending.append(z.get(key, payload=payload, timeout=timeout,
                             consolidation=zenoh.ConsolidationMode.NONE))
    while pending:
        finish(pending.popleft())
    return ok, errors, time.perf_counter() - t0


class Watchers:
    """``n`` zenoh sessions, each subscribed to the run's estimate publications.

    The first one records ``(time, session, {pub: position})`` for the update
    latency; all of them count what they receive.
    """

    def __init__(self, n: int, endpoint: str, key: str, pub_ids: set[str],
                 config_file: str | None = None) -> None:
        from .loadgen_publisher import _open

        self.sessions: list[Any] = []
        self.subs: list[Any] = []
        self.counts = [0] * n
        self.arrivals: list[tuple[float, str, dict[str, int]]] = []
        self.pub_ids = pub_ids
        self.decode_errors = 0
        mono = time.monotonic
        for i in range(n):
            z = _open(endpoint, "client", config_file)
            self.sessions.append(z)
            if i == 0:
                self.subs.append(z.declare_subscriber(key, self._record(mono)))
            else:
                self.subs.append(z.declare_subscriber(key, self._count(i)))

    def _count(self, i: int):
        counts = self.counts

        def on_sample(_s: Any) -> None:
            counts[i] += 1

        return on_sample

    def _record(self, mono):
        arrivals = self.arrivals
        counts = self.counts
        ours = self.pub_ids

        def on_sample(s: Any) -> None:
            t = mono()
            counts[0] += 1
            if len(arrivals) >= MAX_ARRIVALS:
                return
            try:
                body = wire.decode(s.payload.to_bytes())
                pubs = body["estimate"]["stream"]["publishers"]
                arrivals.append((t, body["name"], {p: v for p, v in pubs.items() if p in ours}))
            except Exception:
                self.decode_errors += 1

        return on_sample

    def positions(self) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
        per: dict[tuple[str, str], tuple[list[float], list[int]]] = {}
        for t, name, pubs in list(self.arrivals):
            for p, v in pubs.items():
                ts, vs = per.setdefault((name, p), ([], []))
                ts.append(t)
                vs.append(v)
        return {k: (np.asarray(ts), np.asarray(vs)) for k, (ts, vs) in per.items()}

    def latest(self) -> dict[tuple[str, str], int]:
        out: dict[tuple[str, str], int] = {}
        for _t, name, pubs in list(self.arrivals):
            for p, v in pubs.items():
                key = (name, p)
                if v > out.get(key, -1):
                    out[key] = v
        return out

    def close(self) -> None:
        for sub in self.subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        for z in self.sessions:
            z.close()
        self.subs, self.sessions = [], []


def resolve_config(kind: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """The kind's example config with ``--set`` values on top."""
    import estimators

    cls = estimators.get(kind)
    try:
        base = dict(cls.example_config())
    except NotImplementedError:
        base = {}
    base.update(overrides)
    return base


def session_names(name_prefix: str, n: int) -> list[str]:
    width = max(5, len(str(n - 1)))
    return [f"{name_prefix}/s{i:0{width}d}" for i in range(n)]


def assign(names: list[str], publishers: int) -> list[list[str]]:
    """Sessions per publisher: a partition, or one session each when there are fewer."""
    if publishers <= len(names):
        return [names[k::publishers] for k in range(publishers)]
    return [[names[k % len(names)]] for k in range(publishers)]


def _finite_or_none(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# ===================================================================== the run
class LoadGen:
    def __init__(self, args: argparse.Namespace) -> None:
        self.a = args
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
        self._validate()
        from .cli import parse_set

        self.config = resolve_config(a.kind, parse_set(a.set))
        self.out = self._skeleton()
        created = False
        self.sink_pool: Pool | None = None
        self.base_pool: Pool | None = None
        try:
            self._start_daemon()
            self._create_sessions()
            created = True
            if not a.create_only:
                if a.baseline:
                    self._prepare_baseline()
                self._load_phase()
                if a.baseline:
                    self._baseline_phase()
        finally:
            self.progress.finish()
            for pool in (self.base_pool, self.sink_pool):
                if pool is not None:
                    pool.close()
            self._cleanup(created)
        self.out["load_average_after"] = load_average()
        return self.out

    def _validate(self) -> None:
        a = self.a
        checks = [
            (1 <= a.sessions <= MAX_SESSIONS, f"--sessions must be in [1, {MAX_SESSIONS}]"),
            (a.rows >= 1, "--rows must be >= 1"),
            (a.rate >= 0, "--rate must be >= 0"),
            (0 < a.duration <= MAX_DURATION, f"--duration must be in (0, {MAX_DURATION:.0f}]"),
            (1 <= a.publishers <= MAX_PUBLISHERS, f"--publishers must be in [1, {MAX_PUBLISHERS}]"),
            (a.query_rate >= 0, "--query-rate must be >= 0"),
            (0 <= a.watchers <= MAX_WATCHERS, f"--watchers must be in [0, {MAX_WATCHERS}]"),
            (a.max_messages >= 1, "--max-messages must be >= 1"),
            (a.create_window >= 1, "--create-window must be >= 1"),
        ]
        for ok, message in checks:
            if not ok:
                raise LoadgenError(message)

    def _skeleton(self) -> dict[str, Any]:
        a = self.a
        empty = latency_summary([])
        return {
            "v": 1, "run_id": self.run_id, "kind": a.kind, "config": self.config,
            "sessions": a.sessions, "rows": a.rows, "rate": a.rate, "duration": a.duration,
            "publishers": a.publishers, "query_rate": a.query_rate,
            "query_target": a.query_target, "watchers": a.watchers,
            "spawn_daemon": bool(a.spawn_daemon), "create_only": bool(a.create_only),
            "name_prefix": self.name_prefix, "cpu_count": os.cpu_count(),
            "load_average_before": load_average(),
            "messages_per_s": None, "samples_per_s": None, "sent_messages": 0,
            "sent_samples": 0, "accounted_samples": 0, "accounted_samples_per_s": None,
            "lost": 0, "query_latency_ms": dict(empty), "update_latency_ms": dict(empty),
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
        if errors or len(ok) != len(items):
            raise LoadgenError(f"creating sessions: {len(ok)}/{len(items)} created; first "
                               f"error: {errors[0] if errors else 'missing replies'}")
        self.config = ok[0].get("config", self.config)      # normalised by the daemon
        rss1 = self._rss()["rss"]
        self.out.update(
            config=self.config, create_seconds=secs, create_sessions_per_s=len(ok) / secs,
            daemon_rss_before_create_mb=rss0, daemon_rss_after_create_mb=rss1,
            daemon_rss_per_session_kb=None if rss0 is None or rss1 is None else
            (rss1 - rss0) * 1024.0 / len(ok))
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
                if a.query_rate > 0:
                    target = self.names[0] if a.query_target == "one" else \
                        f"{self.name_prefix}/**"
                    query = pool.start("querier", query_main, {
                        "endpoint": self.endpoint, "zenoh_config": self.zconf,
                        "key": wire.channel_key(a.prefix, target, "estimate"),
                        "expected": 1 if a.query_target == "one" else len(self.names),
                        "rate": a.query_rate, "timeout": a.timeout})
                if self.base_pool is not None:
                    self._start_baseline_publishers()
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
                ingest0 = self._ingest_counters()
                pool.collect(pubs, timeout=a.duration + 60.0,
                             tick=lambda: self._tick(pool, t0, "load", len(pubs)))
                self.progress.finish()
                self._publish_figures([w.result for w in pubs if w.result], t0)
                self._drain(t0)
                self.out["daemon_cpu_percent"] = meter.stop()
                self._ingest_figures(ingest0, self._ingest_counters())
                mem = self._rss()
                self.out["daemon_rss_mb"] = mem["rss"]
                self.out["daemon_rss_peak_mb"] = mem["hwm"]
                if query is not None:
                    pool.collect([query], timeout=a.timeout + 30.0)
                    self._query_figures(query.result or {})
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
                    return {"messages": st["counters"]["messages"], **st["ingest"]}
        except (FrischError, KeyError, TypeError):
            pass
        return None

    def _ingest_figures(self, c0: dict[str, Any] | None, c1: dict[str, Any] | None) -> None:
        if not c0 or not c1:
            return
        passes = c1.get("passes", 0) - c0.get("passes", 0)
        msgs = c1.get("messages", 0) - c0.get("messages", 0)
        self.out.update(
            daemon_messages_per_pass=msgs / passes if passes > 0 else None,
            daemon_backpressure_waits=c1.get("backpressure_waits", 0)
            - c0.get("backpressure_waits", 0))

    def _publish_figures(self, results: list[dict[str, Any]], t0: float) -> None:
        rows = self.a.rows
        sent_msgs = sum(r["sent_messages"] for r in results)
        t_last = max((r["t_last"] for r in results), default=t0)
        secs = max(t_last - t0, 1e-9)
        cpu = sum(r["cpu_seconds"] for r in results)
        self.expected = {(name, r["pub_id"]): n for r in results
                         for name, n in zip(r["names"], r["sent_rows"], strict=True)}
        self.records = [(name, r["pub_id"], se, t) for r in results
                        for name, se, t in r["records"]]
        sent_samples = sum(self.expected.values())
        self.out.update(
            sent_messages=sent_msgs, sent_samples=sent_samples, publish_seconds=secs,
            messages_per_s=sent_msgs / secs, samples_per_s=sent_samples / secs,
            payload_bytes=results[0]["payload_bytes"] if results else None,
            publishers_cpu_percent=100.0 * cpu / secs)
        assert sent_samples == sent_msgs * rows

    def _stats(self) -> dict[str, dict[str, Any]]:
        assert self.client is not None
        key = wire.channel_key(self.a.prefix, f"{self.name_prefix}/**", "stats")
        return {r["name"]: r for r in self.client.request(key, timeout=max(self.a.timeout, 10.0))}

    def _accounted(self, stats: dict[str, dict[str, Any]]) -> int:
        total = 0
        for (name, pub), n in self.expected.items():
            st = stats.get(name)
            if st is not None:
                total += min(int(st["stream"]["publishers"].get(pub, 0)), n)
        return total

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
            accounted = self._accounted(stats)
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
        streams = [s["stream"] for s in stats.values()]
        self.out.update(
            accounted_samples=accounted, lost=sent - accounted,
            accounted_samples_per_s=accounted / max(t_drained - t0, 1e-9),
            accounted_messages_per_s=accounted / self.a.rows / max(t_drained - t0, 1e-9),
            drain_seconds=max(0.0, t_drained - t0 - self.out["publish_seconds"]),
            daemon_accepted_samples=sum(s.get("samples", 0) for s in streams),
            daemon_rejected_samples=sum(s.get("rejected", 0) for s in streams),
            daemon_duplicate_samples=sum(s.get("duplicates", 0) for s in streams),
            daemon_missing_samples=sum(s.get("missing", 0) for s in streams),
            daemon_error_messages=sum(s.get("errors", 0) for s in streams))

    def _query_figures(self, res: dict[str, Any]) -> None:
        lat = res.get("latencies", [])
        n = res.get("queries", 0)
        self.out.update(query_latency_ms=latency_summary(lat), queries=n,
                        queries_per_s=n / self.a.duration, query_incomplete=res.get("incomplete"),
                        query_errors=res.get("errors"))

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

    # ------------------------------------------------------------ baseline
    def _prepare_baseline(self) -> None:
        """Start the sink and the baseline publishers now: they idle until their phase.

        Started before the service phase so that their start-up (seconds of
        imports on a loaded machine) overlaps it instead of adding to it.
        """
        a = self.a
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        specs = self._publisher_specs(endpoint, "b")
        wait_go = 2 * a.duration + a.drain_timeout + a.final_wait + 300.0
        for spec in specs:
            spec["go_timeout"] = wait_go
        self.sink_pool = Pool(0)
        self.sink = self.sink_pool.start("sink", sink_main, {"endpoint": endpoint,
                                                             "prefix": a.prefix,
                                                             "lifetime": wait_go + 600.0},
                                         with_progress=False)
        self.base_pool = Pool(len(specs))
        self.base_specs = specs

    def _start_baseline_publishers(self) -> None:
        self.sink_pool.ready(timeout=60.0)       # publishers in client mode need it listening
        for k, spec in enumerate(self.base_specs):
            self.base_pool.start(f"baseline-{k}", publisher_main, spec)

    def _baseline_phase(self) -> None:
        a = self.a
        pool = self.base_pool
        pool.ready(timeout=120.0)
        unmatched = sum(w.info.get("unmatched", 0) for w in pool.workers if w.info)
        if unmatched:
            raise LoadgenError(f"{unmatched} baseline publishers never matched the sink")
        self.progress.note("baseline: the same publishers against a count-only zenoh "
                           "subscriber ...")
        pubs = list(pool.workers)
        t0 = time.monotonic() + 0.2
        pool.go(t0, t0 + a.duration)
        pool.collect(pubs, timeout=a.duration + 60.0,
                     tick=lambda: self._tick(pool, t0, "raw ", len(pubs)))
        self.progress.finish()
        results = [w.result for w in pubs if w.result]
        sent = sum(r["sent_messages"] for r in results)
        t_last = max(r["t_last"] for r in results)
        received, t_seen = 0, time.monotonic()
        deadline = time.monotonic() + a.drain_timeout
        while time.monotonic() < deadline:
            self.sink.send("count")
            _, received, t_seen = self.sink.expect("count", 10.0)
            if received >= sent:
                break
            time.sleep(0.01)
        # the same definition as accounted_messages_per_s: start -> everything received
        base = received / max(t_seen - t0, 1e-9)
        service = self.out.get("accounted_messages_per_s") or 0.0
        self.out.update(
            baseline_messages_per_s=base, baseline_samples_per_s=base * a.rows,
            baseline_sent_messages=sent, baseline_received_messages=received,
            baseline_lost_messages=sent - received,
            baseline_sent_messages_per_s=sent / max(t_last - t0, 1e-9),
            ratio=service / base if base else None)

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


# ===================================================================== output
def _ms(d: dict[str, Any] | None) -> str:
    if not d or d.get("p50") is None:
        return "-"
    return "  ".join(f"{k} {d[k]:.3f}" for k in LATENCY_KEYS)


def _num(x: Any, fmt: str = "{:,.0f}") -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return fmt.format(x)
    return str(x)


def render_report(r: dict[str, Any]) -> str:
    rows: list[tuple[str, str]] = [
        ("kind / config", f"{r['kind']} {json.dumps(r['config'], separators=(',', ':'))}"),
        ("sessions x rows/msg", f"{r['sessions']} x {r['rows']}"),
        ("sessions created/s", _num(r.get("create_sessions_per_s"))),
    ]
    if not r["create_only"]:
        rows += [
            ("messages/s sent", _num(r["messages_per_s"])),
            ("samples/s sent", _num(r["samples_per_s"])),
            ("samples sent", _num(r["sent_samples"])),
            ("samples accounted", _num(r["accounted_samples"])),
            ("samples/s accounted", _num(r["accounted_samples_per_s"])),
            ("messages/s accounted", _num(r.get("accounted_messages_per_s"))),
            ("lost (sent - accounted)", _num(r["lost"])),
            ("rejected / duplicates", f"{_num(r.get('daemon_rejected_samples'))} / "
                                      f"{_num(r.get('daemon_duplicate_samples'))}"),
            ("query latency ms", _ms(r["query_latency_ms"])),
            ("update latency ms", _ms(r["update_latency_ms"])),
        ]
        if "baseline_messages_per_s" in r:
            rows += [("raw zenoh messages/s received", _num(r["baseline_messages_per_s"])),
                     ("service / raw (received)", _num(r.get("ratio"), "{:.3f}"))]
    rows += [
        ("daemon CPU %", _num(r["daemon_cpu_percent"], "{:.0f}")),
        ("daemon RSS MB", _num(r["daemon_rss_mb"], "{:.1f}")),
        ("daemon RSS / session KB", _num(r.get("daemon_rss_per_session_kb"), "{:.1f}")),
        ("load average", str(r.get("load_average_before"))),
    ]
    if r.get("daemon_pid") is None:
        rows.append(("daemon pid", f"unknown: {r.get('daemon_pid_source')}"))
    return render(("metric", "value"), rows)


def cmd_loadgen(args: argparse.Namespace) -> int:
    try:
        result = LoadGen(args).run()
    except (LoadgenError, WorkerError, RuntimeError, TimeoutError) as exc:
        print(f"frisch loadgen: {exc}", file=sys.stderr)
        return 2
    result = {k: _finite_or_none(v) for k, v in result.items()}
    if args.json:
        print(json.dumps(result))
    else:
        print(render_report(result))
    return 1 if result.get("lost") else 0


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    s = subparsers.add_parser(
        "loadgen", parents=[common], help="load test a daemon: throughput, loss, latencies",
        description="Create sessions, publish synthetic data at a rate while querying and "
                    "watching, then report throughput, loss (exactly 0 when nothing is dropped),"
                    " query and estimate-update latency, daemon CPU and RSS.")
    s.add_argument("--sessions", type=int, default=10, help="sessions to create (10)")
    s.add_argument("--kind", default="bbrf", help="estimator kind (bbrf)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="config value over the kind's example config, JSON where it parses")
    s.add_argument("--rows", type=int, default=1, help="rows per message (1)")
    s.add_argument("--rate", type=float, default=0.0,
                   help="messages/s in total over all publishers (0: as fast as possible)")
    s.add_argument("--duration", type=float, default=5.0, help="publishing seconds (5)")
    s.add_argument("--publishers", type=int, default=1, help="publisher processes (1)")
    s.add_argument("--query-rate", type=float, default=0.0,
                   help="estimate queries per second from a separate process (0: none)")
    s.add_argument("--query-target", choices=("one", "all"), default="one",
                   help="query one session, or every session of the run by wildcard (one)")
    s.add_argument("--watchers", type=int, default=1,
                   help="subscribers to the estimate publications (1; 0: no update latency)")
    s.add_argument("--baseline", action="store_true",
                   help="also run the same publishers against a count-only zenoh subscriber")
    s.add_argument("--spawn-daemon", action="store_true",
                   help="start a frischd on a free loopback port for this run (and stop it)")
    s.add_argument("--publish-interval", type=float, default=None, metavar="SECONDS",
                   help="the spawned daemon's estimate publication period (its default: 0.1)")
    s.add_argument("--daemon-arg", action="append", default=[], metavar="ARG",
                   help="extra frischd argument for --spawn-daemon, repeatable "
                        "(--daemon-arg=--history --daemon-arg=0)")
    s.add_argument("--create-only", action="store_true",
                   help="only create the sessions: creation rate and RSS per session")
    s.add_argument("--create-window", type=int, default=64,
                   help="create/delete queries in flight at once (64)")
    s.add_argument("--max-messages", type=int, default=50_000_000,
                   help="bound on messages published in total (50000000)")
    s.add_argument("--drain-timeout", type=float, default=60.0,
                   help="longest wait for the daemon to account for every row (60)")
    s.add_argument("--drain-idle", type=float, default=10.0,
                   help="give up draining after this many seconds without progress (10)")
    s.add_argument("--final-wait", type=float, default=3.0,
                   help="longest wait for the last estimate publications after the drain (3)")
    s.add_argument("--name-prefix", default=None,
                   help="session names are <name-prefix>/sNNNNN (loadgen/<run id>)")
    s.add_argument("--keep", action="store_true",
                   help="leave the sessions on a running daemon (default: delete them)")
    s.add_argument("--seed", type=int, default=0, help="synthetic data seed (0)")
    s.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    s.set_defaults(func=cmd_loadgen)
