"""Per-sample cost of rls, rfs and rafs for na = nb in {1, 2, 4, 8} (RFS paper Remark 7).

    .venv/bin/python scripts/rfs_bench.py [--seconds 0.5]

Prints microseconds per sample of each kind, measured in the same run
(interleaved rounds, the best of each kept), the
ratio rfs/rafs (the paper: about 1/2) and the growth exponent of each cost
with the number of parameters between consecutive orders (2 = quadratic).
``rfs`` and ``rls`` are fed 50 rows per update, ``rafs`` one row per update
(it solves the offline scheme at every sample). The same cases run under
``frisch bench`` (group ``dynamic``).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from frisch.estimators.bench import feeder, time_per_update
from frisch.estimators.dynamic import arx_rows, default_system

ORDERS = (1, 2, 4, 8)   # as the dynamic cases of ``frisch bench``
BATCH = 50


def _feeder(kind: str, order: int, per_call: int):
    rows = arx_rows(20_000, np.random.default_rng(order), **default_system(order, order, 1))
    return feeder(kind, {"na": order, "nb": order}, rows, per_call)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.3, help="timing per kind and round")
    ap.add_argument("--rounds", type=int, default=5,
                    help="interleaved rounds; the minimum per kind is kept (noisy machines)")
    args = ap.parse_args()
    rows = []
    for order in ORDERS:
        feeders = {"rls": _feeder("rls", order, BATCH), "rfs": _feeder("rfs", order, BATCH),
                   "rafs": _feeder("rafs", order, 1)}
        cost = dict.fromkeys(feeders, float("inf"))
        for _ in range(args.rounds):
            for name, fn in feeders.items():
                cost[name] = min(cost[name], time_per_update(fn, args.seconds))
        rows.append((order, cost))
    print(f"{'na=nb':>6} {'params':>6} {'rls us':>9} {'rfs us':>9} {'rafs us':>10} "
          f"{'rfs/rafs':>9} {'rfs growth':>10} {'rafs growth':>11}")
    prev = None
    for order, cost in rows:
        p = 2 * order
        growth = ("", "")
        if prev is not None:
            q, pc = prev
            f = math.log(p / q)
            growth = (f"{math.log(cost['rfs'] / pc['rfs']) / f:.2f}",
                      f"{math.log(cost['rafs'] / pc['rafs']) / f:.2f}")
        print(f"{order:>6} {p:>6} {cost['rls']:>9.1f} {cost['rfs']:>9.1f} {cost['rafs']:>10.1f} "
              f"{cost['rfs'] / cost['rafs']:>9.3f} {growth[0]:>10} {growth[1]:>11}")
        prev = (p, cost)


if __name__ == "__main__":
    main()
