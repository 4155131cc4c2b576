"""``--metrics-estimates KEYEXPR``: estimate values as Prometheus gauges (``frisch_estimate``).

Opt-in, bounded in cardinality (``metrics_estimates_limit`` series), and
served from the sessions' cached estimate replies, so a scrape does not solve
what the publisher has already solved.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from typing import Any

from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

from frisch import wire

from . import logs
from .config import DaemonConfig
from .registry import Registry
from .replies import estimate_payload

ESTIMATE_MAX_AGE = 1.0   # seconds: a cached estimate this fresh is exported as is


def _gauge(name: str, help_: str, value: float) -> GaugeMetricFamily:
    return GaugeMetricFamily(name, help_, value=value)


class EstimateCollector(Collector):
    """``frisch_estimate{session,key,index}``: estimate values of the opted-in sessions.

    The sessions are those whose name matches ``config.metrics_estimates``
    (a key expression relative to the prefix). Every numeric value of an
    estimate is a series: a scalar has ``index=""``, a vector component
    ``index="i"``, a matrix entry ``index="i,j"`` (booleans are 0/1; strings,
    maps and nulls are left out). At most ``config.metrics_estimates_limit``
    series are exported per scrape; past it, sessions are left out whole
    (in name order), counted in ``dropped`` and logged.

    Values come from the session's cached estimate reply when it is current
    or at most :data:`ESTIMATE_MAX_AGE` seconds old (``publish_interval`` +
    20 solve times for a slow kind, which the publisher refreshes less
    often); otherwise the reply is built once and cached for queries too.
    """

    def __init__(self, registry: Registry, config: DaemonConfig) -> None:
        self.registry = registry
        self.daemon_id = config.id
        self.key = wire.channel_key(config.prefix, config.metrics_estimates, "estimate")
        self.limit = config.metrics_estimates_limit
        self.max_age = ESTIMATE_MAX_AGE
        self.publish_interval = config.publish_interval
        self.series = 0
        self.dropped = 0
        self.dropped_total = 0
        self._lock = threading.Lock()

    def describe(self) -> list[Metric]:
        return []

    def collect(self) -> Iterator[Metric]:
        fam = GaugeMetricFamily("frisch_estimate", "Estimate values of the sessions matching "
                                "--metrics-estimates (scalars: index=\"\"; vectors: "
                                "index=\"i\"; matrices: index=\"i,j\").",
                                labels=["session", "key", "index"])
        with self._lock:
            series = dropped = 0
            sessions = sorted(self.registry.matching(self.key, "estimate"), key=lambda s: s.name)
            for sess in sessions:
                try:
                    # a slow kind is published less often (every ~10 solves' time):
                    # its cached reply is accepted for as long, so no scrape solves it
                    max_age = max(self.max_age, self.publish_interval + 20 * sess.estimate_cost)
                    body = wire.decode(estimate_payload(sess, self.daemon_id,
                                                        max_age).to_bytes())
                    rows = list(flatten_estimate(body.get("estimate") or {}))
                except Exception as exc:     # a session that cannot answer: left out
                    logs.log("metrics_failed", "error", limit_key=(sess.name,),
                             session=sess.name, code="internal", message=repr(exc))
                    continue
                if series + len(rows) > self.limit:
                    dropped += len(rows)
                    continue
                series += len(rows)
                for key, index, value in rows:
                    fam.add_metric([sess.name, key, index], value)
            self.series, self.dropped = series, dropped
            self.dropped_total += dropped
        if dropped:
            logs.log("metrics_estimates_limit", "warn", limit_key=("estimates",),
                     code="limit_exceeded", limit=self.limit, exported=series, dropped=dropped)
        yield fam
        yield _gauge("frisch_estimate_series", "frisch_estimate series exported by this "
                     "scrape.", series)
        yield _gauge("frisch_estimate_series_dropped", "frisch_estimate series left out of "
                     "this scrape (over metrics_estimates_limit).", dropped)
        yield CounterMetricFamily("frisch_estimate_series_dropped",
                                  "frisch_estimate series left out, summed over scrapes.",
                                  value=self.dropped_total)


def flatten_estimate(est: dict[str, Any]) -> Iterator[tuple[str, str, float]]:
    """``(key, index, value)`` for every number in an estimate (see :class:`EstimateCollector`).

    >>> list(flatten_estimate({"theta": [1.5, 2.0], "samples": 3, "kind": "x", "ok": True,
    ...                        "P": [[1, 0]], "stream": {"samples": 3}}))
    [('theta', '0', 1.5), ('theta', '1', 2.0), ('samples', '', 3.0), ('ok', '', 1.0), \
('P', '0,0', 1.0), ('P', '0,1', 0.0)]
    """
    for key, value in est.items():
        if key == "stream":
            continue
        if _is_number(value):
            yield key, "", float(value)
        elif isinstance(value, (list, tuple)):
            for i, item in enumerate(value):
                if _is_number(item):
                    yield key, str(i), float(item)
                elif isinstance(item, (list, tuple)):
                    for j, x in enumerate(item):
                        if _is_number(x):
                            yield key, f"{i},{j}", float(x)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, str)
