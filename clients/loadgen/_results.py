"""Result fields of ``frisch loadgen``: the JSON figures from worker results and daemon counters.

Pure functions, one per phase of the run, each returning the fields that
phase adds to the result (in the order the JSON output lists them);
:class:`frisch.clients.loadgen.LoadGen` collects the inputs and merges the fields.
"""

from __future__ import annotations

from typing import Any

Expected = dict[tuple[str, str], int]          # (session, pub) -> rows sent
Record = tuple[str, str, int, float]           # (session, pub, seq_end, t_put)


def publish_figures(results: list[dict[str, Any]], t0: float,
                    rows: int) -> tuple[Expected, list[Record], dict[str, Any]]:
    """The publishers' results -> (rows sent per session and pub, put records, fields)."""
    sent_msgs = sum(r["sent_messages"] for r in results)
    t_last = max((r["t_last"] for r in results), default=t0)
    secs = max(t_last - t0, 1e-9)
    cpu = sum(r["cpu_seconds"] for r in results)
    expected = {(name, r["pub_id"]): n for r in results
                for name, n in zip(r["names"], r["sent_rows"], strict=True)}
    records = [(name, r["pub_id"], se, t) for r in results for name, se, t in r["records"]]
    sent_samples = sum(expected.values())
    fields = dict(
        sent_messages=sent_msgs, sent_samples=sent_samples, publish_seconds=secs,
        messages_per_s=sent_msgs / secs, samples_per_s=sent_samples / secs,
        payload_bytes=results[0]["payload_bytes"] if results else None,
        publishers_cpu_percent=100.0 * cpu / secs)
    assert sent_samples == sent_msgs * rows
    return expected, records, fields


def count_accounted(expected: Expected, stats: dict[str, dict[str, Any]]) -> int:
    """Rows the daemon accounts for, per ``@stats``, capped at what each publisher sent."""
    total = 0
    for (name, pub), n in expected.items():
        st = stats.get(name)
        if st is not None:
            total += min(int(st["stream"]["publishers"].get(pub, 0)), n)
    return total


def drain_figures(stats: dict[str, dict[str, Any]], sent: int, accounted: int, t0: float,
                  t_drained: float, rows: int, publish_seconds: float) -> dict[str, Any]:
    """The fields once drained: accounted rows and rates, loss, the daemon's stream counters."""
    streams = [s["stream"] for s in stats.values()]
    return dict(
        accounted_samples=accounted, lost=sent - accounted,
        accounted_samples_per_s=accounted / max(t_drained - t0, 1e-9),
        accounted_messages_per_s=accounted / rows / max(t_drained - t0, 1e-9),
        drain_seconds=max(0.0, t_drained - t0 - publish_seconds),
        daemon_accepted_samples=sum(s.get("samples", 0) for s in streams),
        daemon_rejected_samples=sum(s.get("rejected", 0) for s in streams),
        daemon_duplicate_samples=sum(s.get("duplicates", 0) for s in streams),
        daemon_missing_samples=sum(s.get("missing", 0) for s in streams),
        daemon_error_messages=sum(s.get("errors", 0) for s in streams))


def ingest_figures(c0: dict[str, Any] | None, c1: dict[str, Any] | None) -> dict[str, Any]:
    """The daemon's ingest counters before and after the load; {} when it reports none."""
    if not c0 or not c1:
        return {}
    passes = c1.get("passes", 0) - c0.get("passes", 0)
    msgs = c1.get("messages", 0) - c0.get("messages", 0)
    return dict(
        daemon_messages_per_pass=msgs / passes if passes > 0 else None,
        daemon_backpressure_waits=c1.get("backpressure_waits", 0)
        - c0.get("backpressure_waits", 0))
