"""The output of ``frisch loadgen``: the metric/value table and the JSON-safe result.

``render_report`` turns the run's result dict into the table printed
without ``--json``; ``finite_or_none`` maps NaN and infinities to ``None``
so that the JSON output stays valid JSON.
"""

from __future__ import annotations

import json
import math
from typing import Any

from frisch.clients.view import render_table

LATENCY_KEYS = ("p50", "p90", "p99", "p999", "max")


def finite_or_none(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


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
            ("held msg/s (daemon counters)", _num(r.get("held_messages_per_s"))),
            ("held / asked rate", _num(r.get("held_fraction"), "{:.3f}")),
            ("back-pressure waits", _num(r.get("daemon_backpressure_waits"))),
            ("query latency ms (from due)", _ms(r["query_latency_ms"])),
            ("query service ms (from get)", _ms(r.get("query_service_ms"))),
            ("update latency ms", _ms(r["update_latency_ms"])),
        ]
        if r.get("queries_missed"):
            rows.append(("queries missed (behind)", _num(r["queries_missed"])))
        if "baseline_messages_per_s" in r:
            rows += [("raw zenoh messages/s received", _num(r["baseline_messages_per_s"])),
                     ("service / raw (received)", _num(r.get("ratio"), "{:.3f}"))]
        if "baseline_query_latency_ms" in r:
            rows += [("raw queryable latency ms", _ms(r["baseline_query_latency_ms"])),
                     ("query p99 / raw p99", _num(r.get("query_p99_ratio"), "{:.2f}"))]
    rows += [
        ("daemon CPU %", _num(r["daemon_cpu_percent"], "{:.0f}")),
        ("daemon RSS MB", _num(r["daemon_rss_mb"], "{:.1f}")),
        ("daemon RSS / session KB", _num(r.get("daemon_rss_per_session_kb"), "{:.1f}")),
        ("load average", str(r.get("load_average_before"))),
    ]
    if r.get("daemon_pid") is None:
        rows.append(("daemon pid", f"unknown: {r.get('daemon_pid_source')}"))
    return render_table(("metric", "value"), rows)
