#!/usr/bin/env python
"""A/B measurements of proposed daemon hot-path changes, applied as monkeypatches.

An experiment harness, not a product. It patches today's ``service``
internals (Registry.matching, Queries.on_estimate) to measure proposals before
they are written properly. When the service changes, update it or delete it.
(The ingest patches measured here first, poll-instead-of-Event and the lean
parse, are in the service since 68d98be and were removed from this file.)

    # run a patched daemon (what --daemon-cmd of profile_daemon.py can start)
    FRISCH_PATCH=qbytes,ke .venv/bin/python scripts/profile_patches.py daemon --listen ...
    # interleaved A/B runs of one scenario, variants separated by '/' ('' = unpatched)
    .venv/bin/python scripts/profile_patches.py ab wild "/qbytes,ke" --repeat 3

Patches (comma-separated in FRISCH_PATCH):

``ke``      matching() keeps one zenoh.KeyExpr per session instead of building
            one per session per query
``si``      sys.setswitchinterval(FRISCH_SI or 0.0005)
``qbytes``  each session's reply bytes are encoded once per version (from the
            session's per-version estimate cache) and reused; since the service
            split it no longer reads the session's private cache, so a query
            after an update solves once (as the service itself does)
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
}
PRIMARY = {
    "ingest1": lambda r: r["accounted_messages_per_s"],
    "ingest100": lambda r: r["accounted_samples_per_s"],
    "query": lambda r: r["query_latency_ms"]["p99"],
    "wild": lambda r: r["query_latency_ms"]["p99"],
}


def patch(names: set[str]) -> None:
    import zenoh

    from frisch import wire
    from frisch.service import Queries, Registry

    if "si" in names:
        sys.setswitchinterval(float(os.environ.get("FRISCH_SI", "0.0005")))
    if "ke" in names:
        cache: dict[tuple[str, str], Any] = {}

        def matching(self, key_expr: str, channel: str) -> list:
            found = wire.split_channel_key(self.prefix, key_expr)
            if found is not None and found[1] == channel and not any(c in found[0] for c in "*$"):
                s = self.get(found[0])
                return [s] if s is not None else []
            qke = zenoh.KeyExpr(key_expr)
            candidates = self.sessions()
            out = []
            for s in candidates:
                k = cache.get((s.name, channel))
                if k is None:
                    k = cache[(s.name, channel)] = zenoh.KeyExpr(
                        wire.channel_key(self.prefix, s.name, channel))
                if qke.intersects(k):
                    out.append(s)
            return out
        Registry.matching = matching
    if "qbytes" in names:
        encoded: dict[str, tuple[int, bytes, str]] = {}

        def on_estimate(self, query) -> None:
            self.registry.counters["queries"] += 1
            with query:
                try:
                    for sess in self.registry.matching(str(query.key_expr), "estimate"):
                        v = sess.version
                        c = encoded.get(sess.name)
                        if c is None or c[0] != v:
                            with sess.lock:      # the estimate cached per version
                                est = sess.snapshot_estimate()
                            body = {"v": wire.VERSION, "name": sess.name, "kind": sess.kind,
                                    "daemon": self.daemon_id, "time": time.time(),
                                    "estimate": est}
                            c = encoded[sess.name] = (
                                v, wire.encode(body),
                                wire.channel_key(self.prefix, sess.name, "estimate"))
                        query.reply(c[2], c[1])
                except Exception as exc:
                    query.reply_err(wire.encode_error("internal", repr(exc)))
        Queries.on_estimate = on_estimate


def run_daemon(argv: list[str]) -> int:
    names = set(filter(None, os.environ.get("FRISCH_PATCH", "").split(",")))
    patch(names)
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
            d = subprocess.Popen([sys.executable, __file__, "daemon", "--listen",
                                  f"tcp/127.0.0.1:{port}", "--id", f"ab-{port}",
                                  "--log-level", "warn"],
                                 env={**os.environ, "FRISCH_PATCH": v},
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            try:
                time.sleep(3.0)
                out = subprocess.run([frisch, "loadgen", "--connect", f"tcp/127.0.0.1:{port}",
                                      "--duration", str(duration), "--json",
                                      *SCENARIOS[scenario]],
                                     capture_output=True, text=True, timeout=900)
                r = json.loads(out.stdout)
            finally:
                d.terminate()
                d.wait(10)
            val = PRIMARY[scenario](r)
            results[v].append(val)
            u = r["update_latency_ms"]
            print(f"{scenario} [{v or 'none'}] {val:,.2f}  lost={r['lost']} "
                  f"update p50={u['p50']} p99={u['p99']} load={r['load_average_before']}",
                  flush=True)
    for v in variants:
        print(f"== {scenario} [{v or 'none'}] median {statistics.median(results[v]):,.2f} "
              f"runs {[round(x, 2) for x in results[v]]}")
    return 0


def main() -> int:
    if len(sys.argv) >= 2 and sys.argv[1] == "daemon":
        return run_daemon(sys.argv[2:])
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("ab", help="interleaved runs of one scenario over patch sets")
    s.add_argument("scenario", choices=sorted(SCENARIOS))
    s.add_argument("variants", help="patch sets separated by '/', '' = unpatched")
    s.add_argument("--repeat", type=int, default=3)
    s.add_argument("--duration", type=float, default=4.0)
    sub.add_parser("daemon", help="run frischd with FRISCH_PATCH applied")
    a = p.parse_args()
    return ab(a.scenario, a.variants.split("/"), a.repeat, a.duration)


if __name__ == "__main__":
    sys.exit(main())
