"""One ``bbrf`` update per session, one by one against ``BBRF.update_many`` (stacked).

    .venv/bin/python scripts/stacked_bench.py [--sessions 100] [--rounds 10]

For each config and batch size, two sets of ``--sessions`` estimators get the
same batches, one set by ``update`` per estimator and the other by one
``update_many`` call, interleaved round by round in the same run. Prints
microseconds per session update of each path, their ratio (the baseline is
the one-by-one path), and whether every state is bit for bit the same (it
must be: ``check_update_many_equals_update`` asserts it in the suite).
"""

from __future__ import annotations

import argparse
import hashlib
import time
from typing import Any

import numpy as np

from frisch import estimators
from frisch.clients.view import render_table

CONFIGS: list[dict[str, Any]] = [
    {}, {"demean": True}, {"noise_cov": [0.1, 0.1, 0.1]}, {"expiry": 5},
    {"intersection": "robust"}, {"window": "sliding"},
]
ROWS = (1, 5, 100)


def _digest(est: Any) -> str:
    h = hashlib.sha256()
    for key, value in sorted(est.state()["data"].items()):
        h.update(key.encode())
        h.update(np.asarray(value).tobytes())
    return h.hexdigest()


def _case(cfg: dict[str, Any], rows: int, sessions: int, rounds: int) -> list[Any]:
    cls = estimators.get("bbrf")
    one = [cls(n=3, m=20, **cfg) for _ in range(sessions)]
    many = [cls(n=3, m=20, **cfg) for _ in range(sessions)]
    rng = np.random.default_rng(rows)
    t_one = t_many = 0.0
    for _ in range(rounds):
        batches = [cls.simulate({"n": 3, "m": 20}, rows + i % 3, rng) for i in range(sessions)]
        t0 = time.perf_counter()
        for est, x in zip(one, batches, strict=True):
            est.update(x)
        t1 = time.perf_counter()
        cls.update_many(many, batches, lambda i, exc: None)
        t2 = time.perf_counter()
        t_one += t1 - t0
        t_many += t2 - t1
    same = all(_digest(a) == _digest(b) for a, b in zip(one, many, strict=True))
    per = rounds * sessions
    return [str(cfg or "default"), rows, f"{t_one / per * 1e6:.1f}", f"{t_many / per * 1e6:.1f}",
            f"{t_one / t_many:.1f}", "yes" if same else "NO"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=10)
    args = ap.parse_args()
    table = [_case(cfg, rows, args.sessions, args.rounds) for cfg in CONFIGS for rows in ROWS]
    print(render_table(["config (n=3, m=20)", "rows", "one by one us", "stacked us",
                        "ratio", "same state"], table))
    if any(row[-1] != "yes" for row in table):
        raise SystemExit("a stacked state differs from the one-by-one state")


if __name__ == "__main__":
    main()
