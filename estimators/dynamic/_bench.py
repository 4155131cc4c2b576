"""Per-sample cost of the dynamic kinds ``rls``, ``rfs``, ``rafs`` and ``frisch-dynamic``.

``rfs`` is timed against ``rafs`` (the offline Frisch scheme solved at every
sample, RFS paper section 4.1) in the same run; ``ratio`` = rafs cost / rfs
cost, so ``rfs/rafs = 1/ratio`` (the paper: about 1/2; the target: <= 0.1 at
na = nb = 2). ``rls`` (eq. 36, the biased baseline) is timed against ``rfs``.
The recursive kinds are fed 50 rows per update (the per-sample recursion is
what is measured), ``rafs`` one row per update (one solve per sample).

``frisch-dynamic`` (every criterion: Yule-Walker RFS eq. 19-23, covariance
matching and shifted relation of Part II) and ``rafs`` as a kind of its own are
timed against their from-scratch recomputation (a fresh estimator fed every row
so far, then ``estimate()``), see :func:`frisch.estimators.bench.from_scratch_case`:
``frisch-dynamic`` per estimate after a batch of 50 rows, ``rafs`` per sample
(one row, one solve, ``estimate()``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..bench import Case, feeder, from_scratch_case
from ._system import arx_rows, default_system

ORDERS = (1, 2, 4, 8)
BATCH = 50


def _feeder(kind: str, order: int, per_call: int, **cfg) -> Callable[[], int]:
    rows = arx_rows(20_000, np.random.default_rng(order), **default_system(order, order, 1))
    return feeder(kind, {"na": order, "nb": order, **cfg}, rows, per_call)


def cases(quick: bool) -> list[Case]:
    out = []
    for order in ORDERS[:2] if quick else ORDERS:
        size = f"na=nb={order}"
        out.append(Case(
            kind="rfs", size=size, group="dynamic",
            run=_feeder("rfs", order, BATCH),
            baseline=_feeder("rafs", order, 1), baseline_name="rafs",
            note="rfs/rafs = 1/ratio (paper: ~0.5; target <= 0.1 at na=nb=2)"))
        out.append(Case(
            kind="rls", size=size, group="dynamic",
            run=_feeder("rls", order, BATCH),
            baseline=_feeder("rfs", order, BATCH), baseline_name="rfs",
            note="ratio = rfs cost / rls cost"))
    out += _frisch_cases(quick)
    return out


def _frisch_cases(quick: bool) -> list[Case]:
    """``frisch-dynamic`` (all criteria) and ``rafs`` against the from-scratch solve."""
    n_rows, warm = (600, 200) if quick else (4000, 1000)
    out = []
    systems = [(1, 1)] if quick else [(1, 1), (2, 1), (2, 2)]    # (order, inputs)
    for order, m in systems:
        rows = arx_rows(n_rows, np.random.default_rng(order + 10 * m),
                        **default_system(order, order, m))
        for criterion in ("yule-walker", "covariance-matching", "shifted-relation"):
            cfg = {"na": order, "nb": order, "n_inputs": m, "criterion": criterion}
            out.append(from_scratch_case(
                "frisch-dynamic", cfg, f"na=nb={order} m={m} {criterion}", rows=rows,
                warm=warm, batch=BATCH, group="dynamic"))
    for order in ORDERS[:1] if quick else ORDERS[:2]:
        rows = arx_rows(n_rows, np.random.default_rng(order), **default_system(order, order, 1))
        out.append(from_scratch_case(
            "rafs", {"na": order, "nb": order}, f"na=nb={order}", rows=rows, warm=warm,
            batch=1, group="dynamic", note="solve_every=1: one solve per row"))
    return out
