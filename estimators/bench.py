"""Estimator micro-benchmarks (``frisch bench``).

The cases live beside what they measure (``static/_bench.py``, ...): each family
exposes ``bench_cases(quick: bool) -> list[Case]``, and :func:`all_cases` gathers
them (coloured, dynamic, static, toolbox). A
case times an estimator update against its reference formulation *in the same
run* (these machines are noisy: only ratios are comparable across runs).

``ratio`` = baseline cost / kind cost: how many times faster the kind is than
its reference (``rfs`` against repeated offline ``rafs``, ``bbrf`` against the
paper's det-ratio + SVD formulation, ...).
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from . import coloured, dynamic, static, toolbox
from ._registry import create, from_state


@dataclasses.dataclass
class Case:
    """One benchmark row.

    ``run`` and ``baseline`` each perform some updates and return how many;
    both are called repeatedly until ``min_seconds`` have passed.
    """

    kind: str
    size: str
    run: Callable[[], int]
    baseline: Callable[[], int] | None = None
    baseline_name: str = ""
    group: str = ""
    note: str = ""


def time_per_update(fn: Callable[[], int], min_seconds: float = 0.2,
                    max_calls: int = 100_000) -> float:
    """Microseconds per update: best of 3 rounds of >= min_seconds/3 each."""
    fn()  # warm-up (caches, lazy imports, JIT)
    best = float("inf")
    per_round = min_seconds / 3
    for _ in range(3):
        count = 0
        calls = 0
        t0 = time.perf_counter()
        while True:
            count += fn()
            calls += 1
            elapsed = time.perf_counter() - t0
            if elapsed >= per_round or calls >= max_calls:
                break
        best = min(best, elapsed / max(count, 1))
    return best * 1e6


def feeder(kind: str, cfg: dict[str, Any], rows: np.ndarray, per_call: int,
           warm: int = 1000) -> Callable[[], int]:
    """``run`` for a :class:`Case`: ``update(per_call rows)`` on an estimator that has
    seen ``rows[:warm]`` (past the initialisation), cycling through the rest of ``rows``."""
    est = create(kind, **cfg)
    est.update(rows[:warm])
    pos = [warm]

    def run() -> int:
        i = pos[0]
        if i + per_call > len(rows):
            i = warm
        est.update(rows[i:i + per_call])
        pos[0] = i + per_call
        return per_call

    return run


def from_scratch_case(kind: str, cfg: dict[str, Any], size: str, *, rows: np.ndarray,
                      warm: int, batch: int, group: str, note: str = "") -> Case:
    """An accumulate-then-solve kind against its from-scratch recomputation.

    ``run``: ``update(batch rows)`` then ``estimate()`` on a live estimator that
    has seen ``warm`` rows and then every batch so far (restarted from the
    ``warm`` state at the end of ``rows``). ``baseline``: a fresh estimator fed
    ``rows[:k]`` for the same sequence of ``k``, then ``estimate()``. Both count
    one per estimate.
    """
    if warm + batch > rows.shape[0]:
        raise ValueError("not enough rows for one batch after the warm-up")
    start = create(kind, **cfg)
    start.update(rows[:warm])
    start_state = start.state()
    live = {"est": from_state(copy.deepcopy(start_state)), "pos": warm}

    def run() -> int:
        i = live["pos"]
        if i + batch > rows.shape[0]:
            live["est"] = from_state(copy.deepcopy(start_state))
            i = warm
        live["est"].update(rows[i:i + batch])
        live["est"].estimate()
        live["pos"] = i + batch
        return 1

    fresh = {"end": warm}

    def baseline() -> int:
        end = fresh["end"] + batch
        if end > rows.shape[0]:
            end = warm + batch
        fresh["end"] = end
        est = create(kind, **cfg)
        est.update(rows[:end])
        est.estimate()
        return 1

    unit = "us per sample: 1 row" if batch == 1 else f"us per estimate: {batch} rows"
    text = f"{unit} + estimate(), history {warm}..{rows.shape[0]} rows"
    return Case(kind=kind, size=size, run=run, baseline=baseline,
                baseline_name="from scratch: fresh estimator fed all rows so far + estimate()",
                group=group, note=f"{text}; {note}" if note else text)


def all_cases(quick: bool = False, only: str | None = None) -> list[Case]:
    out: list[Case] = []
    for family in (coloured, dynamic, static, toolbox):
        out += family.bench_cases(quick)
    if only:
        wanted = set(only.split(","))
        out = [c for c in out if c.kind in wanted or c.group in wanted]
    return out


def run_cases(cases: list[Case], min_seconds: float = 0.2,
              progress: Callable[[Case], None] | None = None) -> list[dict]:
    rows = []
    for case in cases:
        if progress:
            progress(case)
        us = time_per_update(case.run, min_seconds)
        base = time_per_update(case.baseline, min_seconds) if case.baseline else None
        rows.append({
            "group": case.group or case.kind,
            "kind": case.kind,
            "size": case.size,
            "us_per_update": us,
            "baseline": case.baseline_name or None,
            "baseline_us_per_update": base,
            "ratio": (base / us) if base else None,
            "note": case.note,
        })
    return rows
