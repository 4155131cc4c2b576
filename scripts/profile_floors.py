#!/usr/bin/env python
"""Measure the service floors with ``frisch loadgen --spawn-daemon`` and print a table.

    .venv/bin/python scripts/profile_floors.py [--repeat 3] [--duration 5] [--json FILE]

Every scenario runs ``--repeat`` times against a fresh daemon; the run with
the median primary figure is reported, with the raw-zenoh baseline of the
same run where it has one. The query-latency scenario ingests at half the
1-row maximum measured just before it. The machine's load average is
printed with each row: other work on the 2 cores moves every figure.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

FRISCH = str(Path(sys.executable).parent / "frisch")


def loadgen(args: list[str], timeout: float = 900.0) -> dict[str, Any]:
    cmd = [FRISCH, "loadgen", "--spawn-daemon", "--json", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode not in (0, 1) or not proc.stdout.strip():
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout)


def median_run(args: list[str], key: Callable[[dict[str, Any]], float], repeat: int
               ) -> tuple[dict[str, Any], list[float]]:
    runs: list[dict[str, Any]] = []
    failures = 0
    while len(runs) < repeat:
        try:
            runs.append(loadgen(args))
        except (RuntimeError, subprocess.TimeoutExpired, json.JSONDecodeError) as exc:
            failures += 1
            print(f"  run failed ({failures}): {str(exc)[-300:]}", file=sys.stderr)
            if failures > repeat:
                raise
    values = [key(r) for r in runs]
    med = statistics.median_low(values)
    return runs[values.index(med)], values


def p99(name: str) -> Callable[[dict[str, Any]], float]:
    return lambda r: float(r[name]["p99"] or float("nan"))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--duration", type=float, default=5.0)
    p.add_argument("--json", metavar="FILE", help="also write every chosen run here")
    a = p.parse_args()
    d = ["--duration", str(a.duration)]
    rows: list[tuple[str, str, str, str, str, str]] = []
    chosen: dict[str, Any] = {}

    def add(name: str, floor: str, measured: str, raw: str, ok: bool, r: dict[str, Any],
            values: list[float]) -> None:
        runs = ", ".join(f"{x:.4g}" for x in values)
        rows.append((name, floor, measured, raw, "yes" if ok else "NO",
                     f"{r.get('load_average_before')} runs={runs}"))
        chosen[name] = r
        print(f"  {name}: {measured} (raw {raw}) -> {'met' if ok else 'NOT met'}",
              file=sys.stderr, flush=True)

    # 1. ingest, 1-row messages
    r, v = median_run(["--sessions", "1", "--rows", "1", "--watchers", "0", "--baseline", *d],
                      lambda r: r["accounted_messages_per_s"], a.repeat)
    max_rate = r["accounted_messages_per_s"]
    add("ingest 1-row msgs, 0 loss", ">= 100000 msg/s", f"{max_rate:,.0f} msg/s, lost {r['lost']}",
        f"{r['baseline_messages_per_s']:,.0f} msg/s (ratio {r['ratio']:.2f})",
        max_rate >= 100_000 and r["lost"] == 0, r, v)

    # 2. ingest, 100-row messages into 100 bbrf sessions
    r, v = median_run(["--sessions", "100", "--kind", "bbrf", "--set", "n=3", "--set", "m=20",
                       "--rows", "100", "--watchers", "0", "--baseline", *d],
                      lambda r: r["accounted_samples_per_s"], a.repeat)
    sps = r["accounted_samples_per_s"]
    add("ingest 100-row msgs, 100 bbrf (n=3, m=20)", ">= 1000000 samples/s",
        f"{sps:,.0f} samples/s, lost {r['lost']}",
        f"{r['baseline_samples_per_s']:,.0f} samples/s (ratio {r['ratio']:.2f})",
        sps >= 1_000_000 and r["lost"] == 0, r, v)

    # 3. query latency at half the maximum 1-row ingest
    half = max(1.0, max_rate / 2)
    r, v = median_run(["--sessions", "1", "--rows", "1", "--rate", f"{half:.0f}",
                       "--query-rate", "200", "--watchers", "0", *d],
                      p99("query_latency_ms"), a.repeat)
    q = r["query_latency_ms"]
    add(f"query one session while ingesting {half:,.0f} msg/s", "p99 <= 2 ms",
        f"p50 {q['p50']:.2f} p99 {q['p99']:.2f} max {q['max']:.2f} ms", "-",
        q["p99"] <= 2.0, r, v)

    # 4. wildcard get over 1000 sessions: sessions fed slowly (0.1 msg/s each), then
    #    (information) while every session changes twice a second
    #    and (information) the same with ?max_age=0.5: replies the publisher already built
    for rate, label, extra in (("100", "", []), ("2000", ", all 1000 changing 2x/s", []),
                               ("2000", ", all 1000 changing 2x/s, max_age 0.5 s",
                                ["--query-max-age", "0.5"])):
        r, v = median_run(["--sessions", "1000", "--rows", "10", "--rate", rate,
                           "--query-target", "all", "--query-rate", "20", "--watchers", "0",
                           *extra, *d], p99("query_latency_ms"), a.repeat)
        q = r["query_latency_ms"]
        add(f"wildcard get over 1000 sessions (ingest {rate} msg/s{label})", "p99 <= 10 ms",
            f"p50 {q['p50']:.2f} p99 {q['p99']:.2f} max {q['max']:.2f} ms "
            f"(incomplete {r['query_incomplete']})", "-",
            q["p99"] <= 10.0 and r["query_incomplete"] == 0, r, v)

    # 5. 10 000 sessions in one daemon
    r, v = median_run(["--sessions", "10000", "--create-only"],
                      lambda r: r["create_sessions_per_s"], a.repeat)
    add("10000 sessions: creation", ">= 1000 sessions/s",
        f"{r['create_sessions_per_s']:,.0f} sessions/s", "-",
        r["create_sessions_per_s"] >= 1000, r, v)
    add("10000 sessions: RSS", "<= 200 MB",
        f"{r['daemon_rss_mb']:.1f} MB ({r['daemon_rss_per_session_kb']:.1f} KB/session)", "-",
        (r["daemon_rss_mb"] or 1e9) <= 200, r, [r["daemon_rss_mb"] or float("nan")])

    # 6. update latency at a moderate rate (information, no floor)
    r, v = median_run(["--sessions", "100", "--rows", "10", "--rate", "5000", "--watchers", "1",
                       *d], p99("update_latency_ms"), a.repeat)
    u = r["update_latency_ms"]
    add("estimate-update latency, 100 sessions, 50k samples/s", "(none)",
        f"p50 {u['p50']:.1f} p99 {u['p99']:.1f} ms", "-", True, r, v)

    print("| scenario | floor | measured (median of runs) | raw zenoh, same run | met | "
          "load average, runs |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    if a.json:
        Path(a.json).write_text(json.dumps(chosen, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
