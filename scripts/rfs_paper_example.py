"""The RFS paper's numerical example (section 5, eq. 51), printed as a table.

    .venv/bin/python scripts/rfs_paper_example.py [--samples 5000] [--seed 0]

System eq. 51: na = nb = 2, theta = [-1.5, 0.7, 1, 0.5], sigma_y = 4, sigma_u = 1,
unit-variance white Gaussian input. Prints, at a few sample counts k, the
estimates of rls (eq. 36), rafs (the offline Yule-Walker Frisch scheme at every
step, section 4.1), rfs (sections 4.2-4.4, mu_u = 0.05), the difference
rafs - offline frisch-dynamic at the end (the paper: "identical"), and the
paper's accuracy experiment: rfs driven by the exact scheme's sigma_u, whose
sigma_y differs from the exact one by about 3e-4 after 500 and 3e-7 after 5000
samples in the paper.
"""

from __future__ import annotations

import argparse

import numpy as np

from frisch import estimators
from frisch.estimators.dynamic import arx_rows, yw_path

CHECKPOINTS = (50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000)


def _fmt(v) -> str:
    if v is None:
        return "-"
    return "[" + " ".join(f"{x:7.3f}" for x in v) + "]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mu-u", type=float, default=0.05)
    ap.add_argument("--step-rule", default="constant", choices=("constant", "normalised"))
    args = ap.parse_args()
    n = args.samples
    rows = arx_rows(n, np.random.default_rng(args.seed))
    kinds = {
        "rls": estimators.create("rls", na=2, nb=2),
        "rafs": estimators.create("rafs", na=2, nb=2, solve_every=1),
        "rfs": estimators.create("rfs", na=2, nb=2, mu_u=args.mu_u, step_rule=args.step_rule),
    }
    exact_rfs = estimators.create("rfs", na=2, nb=2)
    regs = exact_rfs.regressors(rows)
    su_path, sy_path, _ = yw_path(regs, 2, 2, exact_rfs.config.n_init - 1)
    lag = exact_rfs.layout.L
    su_rows = np.r_[np.zeros(lag), su_path]
    sy_rows = np.r_[np.zeros(lag), sy_path]

    print("true  theta [ -1.500   0.700   1.000   0.500]  sigma_y 4.000  sigma_u 1.000")
    print(f"{'k':>6} {'kind':>5} {'theta':>34} {'sigma_y':>8} {'sigma_u':>8}")
    pos = 0
    for k in [c for c in CHECKPOINTS if c <= n] + ([n] if n not in CHECKPOINTS else []):
        chunk = rows[pos:k]
        kinds["rls"].update(chunk)
        kinds["rfs"].update(chunk)
        for r in chunk:                      # rafs: one solve per sample
            kinds["rafs"].update(r[None, :])
        exact_rfs.update_with_sigma_u(chunk, su_rows[pos:k])
        pos = k
        for name, est in kinds.items():
            o = est.estimate()
            sy = f"{o['sigma_y']:8.3f}" if o.get("sigma_y") is not None else f"{'-':>8}"
            su = f"{o['sigma_u']:8.3f}" if o.get("sigma_u") is not None else f"{'-':>8}"
            print(f"{k:>6} {name:>5} {_fmt(o.get('theta')):>34} {sy} {su}")
        o = exact_rfs.estimate()
        if o["ready"]:
            print(f"{'':>6} {'':>5} rfs with the exact sigma_u: |sigma_y - exact| = "
                  f"{abs(o['sigma_y'] - sy_rows[k - 1]):.1e}")
    offline = estimators.create("frisch-dynamic", na=2, nb=2)
    offline.update(rows)
    a, b = offline.estimate(), kinds["rafs"].estimate()
    diff = max(abs(x - y) for x, y in zip(a["theta"], b["theta"], strict=True))
    print(f"rafs vs offline frisch-dynamic after {n} samples: max |theta difference| = {diff:.1e}")


if __name__ == "__main__":
    main()
