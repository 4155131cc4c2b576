"""Reproduce the BBRF paper's experiment (Sec. IV) and the real-noise study.

Paper setting: alpha = (1.5, 1.2), x1, x2 ~ N(0, 1), x3 = -(1.5 x1 + 1.2 x2),
m = 20, delta = 0.3 added analytically to every window covariance, 150 Monte
Carlo runs of 10^6 windows each (2 * 10^7 rows per run). That full size
takes a while (about ``runs * windows * 3 us`` on one core); the defaults are
smaller. Examples::

    python scripts/bbrf_paper.py                          # 20 runs x 10^4 windows
    python scripts/bbrf_paper.py --runs 150 --windows 1000000   # the paper's size
    python scripts/bbrf_paper.py --noise real --m 20 100 --coverage 0.95 0.8

``--noise analytic`` (the paper) reports, over the runs: whether the box always
contained alpha, whether its volume was non-increasing, the first window at
which the box became smaller than the total simplex, the final bounds and
volumes. ``--noise real`` adds real Gaussian noise of variance
``delta * var(x_i)`` instead and reports, for the strict and the robust
intersection, how often the box is empty, how often it contains alpha and its
volume against the total simplex of all data.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from frisch import estimators  # noqa: E402
from frisch.estimators.static import bbrf_paper_rows, paper_alpha, paper_noise_variances  # noqa: E402

CHUNK_WINDOWS = 20_000
EARLY = 100          # windows fed one at a time, so the crossing window is exact


def inside(lo, hi, truth) -> bool:
    return bool(((np.asarray(lo) <= truth) & (truth <= np.asarray(hi))).all())


def analytic_run(rng, m, windows, delta, n):
    truth = paper_alpha(n)
    est = estimators.create("bbrf", n=n, m=m, noise_cov=paper_noise_variances(n, delta))
    always_inside, monotone, crossed = True, True, None
    last_vol = np.inf
    done = 0
    while done < windows:
        k = 1 if done < EARLY else min(CHUNK_WINDOWS, windows - done)
        est.update(bbrf_paper_rows(k * m, rng, delta=delta, noise=False, n=n))
        done += k
        out = est.estimate()
        if not out["ready"]:
            continue
        always_inside &= (not out["empty"]) and inside(out["lower"], out["upper"], truth)
        monotone &= out["box_volume"] <= last_vol
        last_vol = out["box_volume"]
        if crossed is None and out["box_volume"] < out["total_simplex_volume"]:
            crossed = done
    return out, always_inside, monotone, crossed


def real_run(rng, m, windows, delta, n, coverage):
    truth = paper_alpha(n)
    est = estimators.create("bbrf", n=n, m=m, intersection="robust", coverage=coverage)
    done = 0
    while done < windows:
        k = min(CHUNK_WINDOWS, windows - done)
        est.update(bbrf_paper_rows(k * m, rng, delta=delta, noise=True, n=n))
        done += k
    out = est.estimate()
    robust_ok = (not out["empty"]) and inside(out["lower"], out["upper"], truth)
    strict_ok = (not out["strict_empty"]) and inside(out["strict_lower"], out["strict_upper"],
                                                     truth)
    return out, robust_ok, strict_ok


def summary(values) -> str:
    v = np.asarray(values, dtype=float)
    return f"mean {v.mean():.4g}  min {v.min():.4g}  max {v.max():.4g}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--windows", type=int, default=10_000, help="windows per run (paper: 10^6)")
    ap.add_argument("--m", type=int, nargs="+", default=[20])
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--delta", type=float, default=0.3)
    ap.add_argument("--noise", choices=("analytic", "real"), default="analytic")
    ap.add_argument("--coverage", type=float, nargs="+", default=[0.95],
                    help="robust coverage(s), real noise only")
    ap.add_argument("--seed", type=int, default=2019)
    args = ap.parse_args(argv)
    truth = paper_alpha(args.n)
    print(f"BBRF {args.noise} noise: n={args.n}, alpha={truth.tolist()}, delta={args.delta}, "
          f"{args.runs} runs x {args.windows} windows")
    for m in args.m:
        if args.noise == "analytic":
            rng = np.random.default_rng([args.seed, m])
            t0 = time.perf_counter()
            res = [analytic_run(rng, m, args.windows, args.delta, args.n)
                   for _ in range(args.runs)]
            dt = time.perf_counter() - t0
            outs = [r[0] for r in res]
            crossed = [r[3] for r in res if r[3] is not None]
            print(f"\nm = {m}  ({dt:.1f} s, {dt / (args.runs * args.windows) * 1e6:.2f} us/window)")
            print(f"  box contained alpha after every window: {sum(r[1] for r in res)}/{args.runs}")
            print(f"  box volume non-increasing:              {sum(r[2] for r in res)}/{args.runs}")
            print(f"  box smaller than total simplex:         {len(crossed)}/{args.runs}"
                  + (f", first at window {summary(crossed)}" if crossed else ""))
            print(f"  final box volume:      {summary([o['box_volume'] for o in outs])}")
            print(f"  total simplex volume:  {summary([o['total_simplex_volume'] for o in outs])}")
            print(f"  window simplex volume: {summary([o['simplex_volume'] for o in outs])}")
            lo = np.array([o["lower"] for o in outs])
            hi = np.array([o["upper"] for o in outs])
            for i in range(args.n - 1):
                print(f"  alpha_{i + 1} = {truth[i]}: gamma {summary(lo[:, i])}; "
                      f"mu {summary(hi[:, i])}")
            print(f"  windows rejected (Maxcor != 1): "
                  f"{summary([o['windows_rejected'] for o in outs])}")
            continue
        for cov in args.coverage:
            rng = np.random.default_rng([args.seed, m, int(cov * 1000)])
            t0 = time.perf_counter()
            res = [real_run(rng, m, args.windows, args.delta, args.n, cov)
                   for _ in range(args.runs)]
            dt = time.perf_counter() - t0
            outs = [r[0] for r in res]
            tot = np.array([o["total_simplex_volume"] for o in outs])
            rob = np.array([o["box_volume"] for o in outs])
            strict = np.array([o["strict_box_volume"] for o in outs])
            acc = np.array([o["windows"] / (o["windows"] + o["windows_rejected"]) for o in outs])
            print(f"\nm = {m}, coverage = {cov}  ({dt:.1f} s)")
            print(f"  windows with Maxcor = 1: {summary(acc)}")
            print(f"  strict: empty {sum(o['strict_empty'] for o in outs)}/{args.runs}, "
                  f"contains alpha {sum(r[2] for r in res)}/{args.runs}, "
                  f"volume {summary(strict)}")
            print(f"  robust: empty {sum(o['empty'] for o in outs)}/{args.runs}, "
                  f"contains alpha {sum(r[1] for r in res)}/{args.runs}, "
                  f"volume {summary(rob)}, smaller than total simplex "
                  f"{int((rob < tot).sum())}/{args.runs}")
            print(f"  total simplex volume: {summary(tot)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
