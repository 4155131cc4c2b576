#!/usr/bin/env python
"""A/B measurements of proposed daemon changes, applied as monkeypatches.

An experiment harness, not a product. It patches today's ``service``
internals to measure proposals before they are written properly. When the
service changes, update it or delete it. (Patches whose result is in the
service were removed from this file: the ingest poll and lean parse since
68d98be, the per-session key cache and the per-version reply bytes since the
registry's match cache and the sessions' reply cache.)

    # run a patched daemon
    FRISCH_PATCH=front .venv/bin/python scripts/profile_patches.py daemon --listen ...
    # interleaved A/B runs of one scenario, variants separated by '/' ('' = unpatched)
    .venv/bin/python scripts/profile_patches.py ab monitoring "/front/front,direct" --repeat 3 \
        --duration 30

Patches (comma-separated in FRISCH_PATCH):

``si``      sys.setswitchinterval(FRISCH_SI or 0.0005)
``front``   a process split at its best case: the daemon's ``@estimate`` queryable is
            undeclared and a separate "front" process (this script, ``front``)
            answers ``@estimate`` queries from the last estimate publication of each
            session, which it subscribes to. Its answers are up to
            ``publish_interval`` old, so it serves less than an exact query does: the
            figure is a lower bound for what moving the queryables out of the
            daemon's interpreter can give, not a design. The queries reach the front
            through the daemon's zenoh runtime (the daemon routes them) ...
``direct``  ... or, with ``front``, directly: the front listens on a port of its own
            and the load generator's query process connects there
            (``frisch loadgen --query-connect``), so no query crosses the daemon.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent

SCENARIOS: dict[str, list[str]] = {
    "ingest1": ["--sessions", "1", "--rows", "1", "--watchers", "0"],
    "ingest100": ["--sessions", "100", "--rows", "100", "--kind", "bbrf", "--set", "n=3",
                  "--set", "m=20", "--watchers", "1"],
    "query": ["--sessions", "1", "--rows", "1", "--rate", "30000", "--query-rate", "200",
              "--watchers", "0"],
    "wild": ["--sessions", "1000", "--rows", "10", "--rate", "100", "--query-target", "all",
             "--query-rate", "20", "--watchers", "0"],
    # the preset (200 bbrf sessions at 80 000 msg/s, 50 queries/s, 2 watchers), with the raw
    # zenoh queryable of the same run
    "monitoring": ["--scenario", "monitoring", "--baseline"],
}
PRIMARY = {
    "ingest1": lambda r: r["accounted_messages_per_s"],
    "ingest100": lambda r: r["accounted_samples_per_s"],
    "query": lambda r: r["query_latency_ms"]["p99"],
    "wild": lambda r: r["query_latency_ms"]["p99"],
    "monitoring": lambda r: r["query_latency_ms"]["p99"],
}


def patch(names: set[str], argv: list[str]) -> None:
    if "si" in names:
        sys.setswitchinterval(float(os.environ.get("FRISCH_SI", "0.0005")))
    if "front" in names:
        from frisch.service import Queries

        listen = argv[argv.index("--listen") + 1]
        prefix = argv[argv.index("--prefix") + 1] if "--prefix" in argv else "frisch"
        declare = Queries.declare

        def declare_without_estimate(self: Any, z: Any) -> None:
            declare(self, z)
            self._entities.pop(0).undeclare()        # @estimate is declared first
            self.front = subprocess.Popen([sys.executable, __file__, "front", listen, prefix,
                                           os.environ.get("FRISCH_FRONT_LISTEN", "")])
        Queries.declare = declare_without_estimate


def front(daemon: str, prefix: str, listen: str) -> int:
    """Answer ``<prefix>/**/@estimate`` from the daemon's last publication of each session."""
    import threading

    import zenoh

    from frisch.clients import zenoh_config

    cache: dict[str, Any] = {}                    # key -> the last publication's ZBytes
    lock = threading.Lock()

    def keep(sample: Any) -> None:
        with lock:
            cache[str(sample.key_expr)] = sample.payload

    def answer(query: Any) -> None:
        with query:
            key = str(query.key_expr)
            with lock:
                hit = cache.get(key)
                found = ([(key, hit)] if hit is not None else
                         [(k, v) for k, v in cache.items() if query.key_expr.intersects(k)])
            for k, payload in found:
                query.reply(k, payload)

    conf = zenoh_config(daemon, mode="peer", listen=[listen] if listen else None)
    parent = os.getppid()
    with zenoh.open(conf) as z:
        sub = z.declare_subscriber(f"{prefix}/**/@estimate", keep)
        qbl = z.declare_queryable(f"{prefix}/**/@estimate", answer)
        while os.getppid() == parent:             # ends with the daemon
            time.sleep(0.2)
        qbl.undeclare()
        sub.undeclare()
    return 0


def run_daemon(argv: list[str]) -> int:
    names = set(filter(None, os.environ.get("FRISCH_PATCH", "").split(",")))
    patch(names, argv)
    print(f"frischd patches: {sorted(names)}", file=sys.stderr)
    from frisch.service.main import main
    return main(argv)


def ab(scenario: str, variants: list[str], repeat: int, duration: float) -> int:
    from frisch.clients.loadgen import free_port

    frisch = str(Path(sys.executable).parent / "frisch")
    results: dict[str, list[float]] = {v: [] for v in variants}
    for _ in range(repeat):
        for v in variants:                       # interleaved: load drifts hit all alike
            port = free_port()
            env = {**os.environ, "FRISCH_PATCH": v}
            extra: list[str] = []
            if "direct" in v.split(","):
                front_at = f"tcp/127.0.0.1:{free_port()}"
                env["FRISCH_FRONT_LISTEN"] = front_at
                extra = ["--query-connect", front_at]
            d = subprocess.Popen([sys.executable, __file__, "daemon", "--listen",
                                  f"tcp/127.0.0.1:{port}", "--id", f"ab-{port}",
                                  "--log-level", "warn"], env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            try:
                time.sleep(3.0)
                out = subprocess.run([frisch, "loadgen", "--connect", f"tcp/127.0.0.1:{port}",
                                      *SCENARIOS[scenario], "--duration", str(duration),
                                      "--json", *extra],
                                     capture_output=True, text=True, timeout=900)
                r = json.loads(out.stdout)
            finally:
                d.terminate()
                d.wait(10)
            if "runs" in r:                      # a --scenario preset: its one run
                r = r["runs"][""]
            val = PRIMARY[scenario](r)
            results[v].append(val)
            u, q = r["update_latency_ms"], r["query_latency_ms"]
            raw = (r.get("baseline_query_latency_ms") or {}).get("p99")
            print(f"{scenario} [{v or 'none'}] {val:,.2f}  lost={r['lost']} "
                  f"query p50={q['p50']} p99={q['p99']} (raw p99 {raw}) "
                  f"incomplete={r['query_incomplete']} held={r['held_fraction']:.3f} "
                  f"update p50={u['p50']} p99={u['p99']} "
                  f"cpu={r['daemon_cpu_percent'] or 0:.0f}% load={r['load_average_before']}",
                  flush=True)
    for v in variants:
        print(f"== {scenario} [{v or 'none'}] median {statistics.median(results[v]):,.2f} "
              f"runs {[round(x, 2) for x in results[v]]}")
    return 0


def main() -> int:
    if len(sys.argv) >= 2 and sys.argv[1] == "daemon":
        return run_daemon(sys.argv[2:])
    if len(sys.argv) == 5 and sys.argv[1] == "front":
        return front(*sys.argv[2:5])
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("ab", help="interleaved runs of one scenario over patch sets")
    s.add_argument("scenario", choices=sorted(SCENARIOS))
    s.add_argument("variants", help="patch sets separated by '/', '' = unpatched")
    s.add_argument("--repeat", type=int, default=3)
    s.add_argument("--duration", type=float, default=4.0)
    sub.add_parser("daemon", help="run frischd with FRISCH_PATCH applied")
    sub.add_parser("front", help="the front process of the 'front' patch (started by it)")
    a = p.parse_args()
    return ab(a.scenario, a.variants.split("/"), a.repeat, a.duration)


if __name__ == "__main__":
    sys.exit(main())
