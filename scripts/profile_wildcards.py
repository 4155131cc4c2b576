#!/usr/bin/env python
"""The Python cost of answering one exact wildcard ``@estimate`` query, offline.

    .venv/bin/python scripts/profile_wildcards.py [--sessions 1000] [--changed 5]
        [--queries 200] [--rounds 3] [--cold]

A daemon without a network holds ``--sessions`` ``bbrf`` sessions (n=3,
m=20). Before each query, ``--changed`` of them get 10 rows through the
ingest pass and are re-cached as the publisher would. Then one query's
look at the cached replies is timed two ways, interleaved in each round:
the full check of every matching session's cached reply against its tag
(``replies.cached_replies``, what a new wildcard costs) and the refresh
from the change journal (``WildcardReplies.exact``, what a repeated one
costs). ``--cold`` sweeps 64 MB between the feed and the query, so the
sessions' objects are out of the CPU caches, as in a busy daemon. Prints
the medians and their ratio per round; the replies are not sent.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from frisch import estimators, wire
from frisch.service import Daemon, DaemonConfig
from frisch.service.replies import cached_replies, estimate_payload
from frisch.service.wildcards import WildcardReplies

KEY = "frisch/w/**/@estimate"
CONFIG = {"n": 3, "m": 20}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=1000)
    ap.add_argument("--changed", type=int, default=5)
    ap.add_argument("--queries", type=int, default=200, help="timed queries per way and round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cold", action="store_true", help="evict the CPU caches before each")
    args = ap.parse_args()
    d = Daemon(DaemonConfig(listen=[], id="profile"))
    names = [f"w/s{i:05d}" for i in range(args.sessions)]
    for name in names:
        d.registry.add(name, "bbrf", CONFIG)
    rng = np.random.default_rng(1)
    simulate = estimators.get("bbrf").simulate
    seqs = dict.fromkeys(names, 0)
    junk = np.ones(8 << 20)                     # 64 MB

    def feed() -> None:
        chosen = [names[i] for i in rng.choice(len(names), size=args.changed, replace=False)]
        batch = []
        for name in chosen:
            batch.append((f"frisch/{name}/@samples",
                          wire.encode_samples(simulate(CONFIG, 10, rng), pub="p",
                                              seq=seqs[name])))
            seqs[name] += 10
        d.ingest.process(batch)
        for name in chosen:                     # the publisher re-caches them
            estimate_payload(d.registry.get(name), "profile")

    wildcards = WildcardReplies(d.registry.journal, "profile")
    ways: dict[str, Callable[[list], object]] = {
        "full check": lambda m: cached_replies(m, "profile"),
        "journal": lambda m: wildcards.exact(KEY, m),
    }
    for way in ways.values():
        way(d.registry.matching(KEY, "estimate"))

    def timed(way: Callable[[list], object]) -> float:
        times = []
        for _ in range(args.queries):
            feed()
            if args.cold:
                junk.sum()
            matched = d.registry.matching(KEY, "estimate")
            t0 = time.perf_counter()
            way(matched)
            times.append(time.perf_counter() - t0)
        return statistics.median(times) * 1e3

    print(f"{args.sessions} sessions, {args.changed} changed before each query"
          f"{', cold caches' if args.cold else ''}: median ms of one query's look")
    print(f"{'round':>5}  {'full check':>10}  {'journal':>8}  {'journal / full':>14}")
    for r in range(args.rounds):
        full, journal = (timed(way) for way in ways.values())
        print(f"{r + 1:>5}  {full:>10.3f}  {journal:>8.3f}  {journal / full:>14.2f}")
    print("journal refreshes", wildcards.refreshes, "builds", wildcards.builds,
          "sessions checked", wildcards.checked)


if __name__ == "__main__":
    main()
