"""Benchmarks of the coloured-output-noise kinds (``frisch-coloured``, ``rfs-coloured``).

``rfs-coloured`` (one recursion of Linden & Burnham 2008 §4 per sample) is timed
against its reference: re-solving the offline two-step scheme (§3.2) after every
sample, i.e. ``frisch-coloured`` update of one row followed by ``estimate()``.
``frisch-coloured`` alone is timed for its per-row covariance update (eq. 44),
with the per-sample offline solve as its baseline, so the table shows what
"solve on demand" costs compared with "solve every sample".
"""

from __future__ import annotations

import numpy as np

from .._registry import create
from ..bench import Case
from ._example import coloured_rows

_SIZES = ((1, 1, 2), (2, 2, 3))
_WARM = 2000


def _feeder(kind: str, cfg: dict, block: int, solve: bool, seed: int):
    """A closure feeding ``block`` rows one at a time; ``solve`` adds ``estimate()``."""
    rows = coloured_rows(_WARM + 20_000, np.random.default_rng(seed),
                         na=cfg["na"], nb=cfg["nb"])
    est = create(kind, **cfg)
    est.update(rows[:_WARM])
    pos = [_WARM]

    def run() -> int:
        i = pos[0]
        if i + block > rows.shape[0]:
            i = _WARM
        for j in range(i, i + block):
            est.update(rows[j:j + 1])
            if solve:
                est.estimate()
        pos[0] = i + block
        return block

    return run


def cases(quick: bool) -> list[Case]:
    block = 20 if quick else 100
    out: list[Case] = []
    sizes = _SIZES[:1] if quick else _SIZES
    for na, nb, l in sizes:  # noqa: E741
        cfg = {"na": na, "nb": nb, "l": l}
        size = f"na={na},nb={nb},l={l}"
        out.append(Case(
            kind="rfs-coloured", size=size, group="coloured",
            run=_feeder("rfs-coloured", cfg, block, solve=False, seed=1),
            baseline=_feeder("frisch-coloured", cfg, block, solve=True, seed=1),
            baseline_name="frisch-coloured update+estimate per sample",
            note="one recursion (Newton sigma_u, RIV, Newton alpha) per sample",
        ))
        out.append(Case(
            kind="frisch-coloured", size=size, group="coloured",
            run=_feeder("frisch-coloured", cfg, block, solve=False, seed=2),
            baseline=_feeder("frisch-coloured", cfg, block, solve=True, seed=2),
            baseline_name="frisch-coloured update+estimate per sample",
            note="covariance update only; the two-step solve runs in estimate()",
        ))
    return out
