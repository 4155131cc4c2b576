"""Result fields of ``frisch loadgen``: the JSON figures from worker results and daemon counters.

Pure functions, one per phase of the run, each returning the fields that
phase adds to the result (in the order the JSON output lists them);
:class:`frisch.clients.loadgen.LoadGen` collects the inputs and merges the fields.
"""

from __future__ import annotations

from typing import Any

from ._latency import LatencyHistogram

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


Reading = tuple[float, int, int, int]          # (time, samples, messages, backpressure waits)


def steady_window(t0: float, duration: float) -> tuple[float, float]:
    """The steady part of the publishing window: after a warm-up of 10 % (0.5-10 s)."""
    warm = min(max(0.1 * duration, 0.5), 10.0, 0.5 * duration)
    return t0 + warm, t0 + duration


def held_figures(readings: list[Reading], t0: float, duration: float,
                 rate: float) -> dict[str, Any]:
    """The rate the daemon held, from its own counters read during the load.

    ``readings``: the daemon status's ``counters.samples`` (accepted rows),
    ``counters.messages`` and ``ingest.backpressure_waits`` with the time of
    each reading. Over the steady window (:func:`steady_window`): the first
    reading at or after its start to the last one at or before its end
    (falling back to the first and last readings when fewer than two fall
    inside). ``held_fraction`` = held messages/s / the asked ``rate``.
    """
    out: dict[str, Any] = dict(held_samples_per_s=None, held_messages_per_s=None,
                               held_fraction=None, held_window_seconds=None,
                               held_backpressure_waits=None, held_readings=len(readings))
    start, end = steady_window(t0, duration)
    inside = [r for r in readings if start <= r[0] <= end + 0.05]
    pick = inside if len(inside) >= 2 else readings
    if len(pick) < 2:
        return out
    a, b = pick[0], pick[-1]
    dt = b[0] - a[0]
    if dt <= 0:
        return out
    out.update(held_samples_per_s=(b[1] - a[1]) / dt, held_messages_per_s=(b[2] - a[2]) / dt,
               held_window_seconds=dt, held_backpressure_waits=b[3] - a[3])
    if rate > 0:
        out["held_fraction"] = out["held_messages_per_s"] / rate
    return out


def query_figures(res: dict[str, Any], duration: float, prefix: str = "") -> dict[str, Any]:
    """The query worker's result -> latency (from the intended send time), service time, counts."""
    lat = LatencyHistogram.decode(res.get("latency") or {})
    svc = LatencyHistogram.decode(res.get("service") or {})
    n = res.get("queries", 0)
    return {
        f"{prefix}query_latency_ms": lat.summary(),
        f"{prefix}query_service_ms": svc.summary(), f"{prefix}queries": n,
        f"{prefix}queries_per_s": n / duration,
        f"{prefix}query_incomplete": res.get("incomplete"),
        f"{prefix}query_errors": res.get("errors"),
        f"{prefix}queries_missed": res.get("missed")}


def query_ratio(out: dict[str, Any]) -> dict[str, Any]:
    """``query_p99_ratio``: the daemon's query p99 over the raw zenoh queryable's, same run."""
    q = (out.get("query_latency_ms") or {}).get("p99")
    b = (out.get("baseline_query_latency_ms") or {}).get("p99")
    return {"query_p99_ratio": q / b} if q is not None and b else {}
