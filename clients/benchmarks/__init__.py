"""Estimator micro-benchmarks (``frisch bench``).

Each module in this package exposes ``cases(quick: bool) -> list[Case]``. A
case times an estimator update against its reference formulation *in the same
run* (these machines are noisy: only ratios are comparable across runs).

``ratio`` = baseline cost / kind cost: how many times faster the kind is than
its reference (``rfs`` against repeated offline ``rafs``, ``bbrf`` against the
paper's det-ratio + SVD formulation, ...).
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
import time
from collections.abc import Callable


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


def all_cases(quick: bool = False, only: str | None = None) -> list[Case]:
    out: list[Case] = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "cases"):
            out += mod.cases(quick)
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
