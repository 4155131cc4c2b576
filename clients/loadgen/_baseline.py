"""The ``--baseline`` phase of ``frisch loadgen``: the run's publishers against a raw sink.

The same publisher processes and pattern as the service phase, pointed at a
count-only zenoh subscriber (:mod:`._sink`) on a free loopback port instead of
the daemon; ``ratio`` = the service's accounted rate / the sink's received rate.

With ``--query-rate``, a second process (:mod:`._sink` without its
subscriber) runs a raw zenoh queryable on the run's query key that answers
with the daemon's own replies (captured just before the baseline phase), and
the same query process, at the same rate and for the same time, queries it
while the baseline publishers publish to the sink (so the machine carries the
same publishing load, but the raw queryable does not ingest it):
``baseline_query_latency_ms`` is the raw zenoh figure of the same run, and
``query_p99_ratio`` = the service's query p99 / the raw one.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

from ._daemon import free_port
from ._latency import LatencyHistogram
from ._publisher import publisher_main
from ._query import query_main
from ._setup import LoadgenError
from ._sink import sink_main
from ._workers import Pool

Tick = Callable[[Pool, float, str, int], None]


class Baseline:
    """Start the sink and the baseline publishers now: they idle until :meth:`run`.

    Started before the service phase so that their start-up (seconds of
    imports on a loaded machine) overlaps it instead of adding to it.
    ``make_specs(endpoint, tag)`` gives the publisher specs of the run.
    """

    def __init__(self, a: argparse.Namespace,
                 make_specs: Callable[[str, str], list[dict[str, Any]]],
                 query_spec: Callable[[str], dict[str, Any] | None] | None = None) -> None:
        self.a = a
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.specs = make_specs(endpoint, "b")
        port = int(endpoint.rsplit(":", 1)[1])
        q_port = free_port()
        for _ in range(20):              # two calls can return the same free port
            if q_port != port:
                break
            q_port = free_port()
        q_endpoint = f"tcp/127.0.0.1:{q_port}"
        self.query_spec = query_spec(q_endpoint) if query_spec is not None else None
        wait_go = 2 * a.duration + a.drain_timeout + a.final_wait + 300.0
        for spec in self.specs:
            spec["go_timeout"] = wait_go
        self.sink_pool = Pool(0)
        self.sink = self.sink_pool.start("sink", sink_main, {
            "endpoint": endpoint, "prefix": a.prefix, "lifetime": wait_go + 600.0},
            with_progress=False)
        self.queryable: Any = None
        if self.query_spec is not None:
            self.query_spec["go_timeout"] = wait_go
            self.queryable = self.sink_pool.start("raw-queryable", sink_main, {
                "endpoint": q_endpoint, "prefix": a.prefix, "lifetime": wait_go + 600.0,
                "subscribe": False, "query_key": self.query_spec["key"]}, with_progress=False)
        self.pool = Pool(len(self.specs) + (self.query_spec is not None))
        self.querier: Any = None

    def start_publishers(self) -> None:
        self.sink_pool.ready(timeout=60.0)       # publishers in client mode need it listening
        for k, spec in enumerate(self.specs):
            self.pool.start(f"baseline-{k}", publisher_main, spec)
        if self.query_spec is not None:
            self.querier = self.pool.start("baseline-querier", query_main, self.query_spec)

    n_served = 0

    def serve(self, replies: list[tuple[str, bytes]]) -> None:
        """Give the raw queryable the replies it answers with (the daemon's, captured)."""
        self.queryable.send("serve", replies)
        self.n_served = int(self.queryable.expect("serving", 30.0)[1])

    def run(self, progress: Any, tick: Tick, service_rate: float) -> dict[str, Any]:
        """Publish for ``--duration``, count what the sink received; -> the baseline fields."""
        a = self.a
        pool = self.pool
        pool.ready(timeout=120.0)
        unmatched = sum(w.info.get("unmatched", 0) for w in pool.workers if w.info)
        if unmatched:
            raise LoadgenError(f"{unmatched} baseline publishers never matched the sink")
        progress.note("baseline: the same publishers against a count-only zenoh subscriber ...")
        pubs = [w for w in pool.workers if w is not self.querier]
        t0 = time.monotonic() + 0.2
        pool.go(t0, t0 + a.duration)
        pool.collect(pubs, timeout=a.duration + 60.0,
                     tick=lambda: tick(pool, t0, "raw ", len(pubs)))
        progress.finish()
        queries: dict[str, Any] = {}
        if self.querier is not None:
            pool.collect([self.querier], timeout=a.timeout + 30.0)
            res = self.querier.result or {}
            queries = dict(
                baseline_query_latency_ms=LatencyHistogram.decode(res.get("latency") or {})
                .summary(),
                baseline_query_service_ms=LatencyHistogram.decode(res.get("service") or {})
                .summary(),
                baseline_queries=res.get("queries"),
                baseline_query_incomplete=res.get("incomplete"),
                baseline_replies_served=self.n_served)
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
        return dict(
            baseline_messages_per_s=base, baseline_samples_per_s=base * a.rows,
            baseline_sent_messages=sent, baseline_received_messages=received,
            baseline_lost_messages=sent - received,
            baseline_sent_messages_per_s=sent / max(t_last - t0, 1e-9),
            ratio=service_rate / base if base else None, **queries)

    def close(self) -> None:
        self.pool.close()
        self.sink_pool.close()
