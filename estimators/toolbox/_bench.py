"""Per-update cost of the toolbox kinds: noisy-ar, frisch-pair, blind-fir and eiv-filter.

``noisy-ar``, ``frisch-pair`` and ``blind-fir`` accumulate a covariance and
solve on request (Part III eq. 14-17 and the high-order Yule-Walker search;
Part I Criterion 1; Part III eq. 8-11 and the shifted relation). One update is
what a monitor does: feed a batch of rows, ask for ``estimate()``. It is timed
against the from-scratch batch recomputation in the same run: a fresh
estimator fed every row so far, then ``estimate()``. Both sides cycle over the
same stretch of the stream, so they see the same row counts and solve the
same problems; ``ratio`` = from-scratch cost / kind cost (close to 1 where the
solve dominates, growing with the history where accumulation does).

``eiv-filter`` (Part III eq. 27-35) is timed per sample: one row and an
``estimate()`` (which carries the last ``window`` filtered samples), against
the offline interpolation of eq. 24 and its variances (eq. 26),
:func:`frisch.estimators.toolbox.interpolate`, recomputed over the last ``window``
samples at every sample.

:func:`from_scratch_case` is also used by :mod:`.dynamic` for ``frisch-dynamic``
and ``rafs``.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from .._registry import create, from_state, get
from ..bench import Case, from_scratch_case
from ._eiv_filter import EXAMPLE1
from ._interpolation import interpolate


def _sim(kind: str, cfg: dict[str, Any], n_rows: int, seed: int) -> np.ndarray:
    return get(kind).simulate(cfg, n_rows, np.random.default_rng(seed))


def _eiv_filter_case(window: int, n_rows: int) -> Case:
    cfg = {**EXAMPLE1, "window": window}
    rows = _sim("eiv-filter", cfg, n_rows, 11)
    warm = window
    start = create("eiv-filter", **cfg)
    start.update(rows[:warm])
    start_state = start.state()
    live = {"est": from_state(copy.deepcopy(start_state)), "pos": warm}

    def run() -> int:
        i = live["pos"]
        if i >= rows.shape[0]:
            live["est"] = from_state(copy.deepcopy(start_state))
            i = warm
        live["est"].update(rows[i:i + 1])
        live["est"].estimate()
        live["pos"] = i + 1
        return 1

    noise = (cfg["sigma_u"], cfg["sigma_y"], cfg.get("sigma_yu", 0.0))
    off = {"end": warm}

    def baseline() -> int:
        end = off["end"] + 1
        if end > rows.shape[0]:
            end = warm + 1
        off["end"] = end
        interpolate(rows[end - window:end], cfg["alpha"], cfg["beta"], *noise)
        return 1

    return Case(kind="eiv-filter", size=f"n=3 window={window}", run=run, baseline=baseline,
                baseline_name="interpolate() (eq. 24, 26) over the last window, per sample",
                group="toolbox",
                note="us per sample: one row + estimate() (Part III Example 1 model)")


def cases(quick: bool) -> list[Case]:
    n_rows, warm, batch = (600, 200, 50) if quick else (4000, 1000, 50)
    out: list[Case] = []
    for n in (2,) if quick else (2, 4, 8):
        cfg = {"n": n}
        out.append(from_scratch_case("noisy-ar", cfg, f"n={n} q={n}",
                                     rows=_sim("noisy-ar", cfg, n_rows, n), warm=warm,
                                     batch=batch, group="toolbox"))
    for n in (3,) if quick else (3, 4, 6):
        cfg = {"n": n}
        out.append(from_scratch_case("frisch-pair", cfg, f"n={n}",
                                     rows=_sim("frisch-pair", cfg, n_rows, n), warm=warm,
                                     batch=batch, group="toolbox",
                                     note="alternating experiments g=0/1"))
    for n in (2,) if quick else (2, 4):
        cfg = {"n": n}
        out.append(from_scratch_case("blind-fir", cfg, f"n={n}",
                                     rows=_sim("blind-fir", cfg, n_rows, n), warm=warm,
                                     batch=batch, group="toolbox"))
    for window in (50,) if quick else (50, 200, 800):
        out.append(_eiv_filter_case(window, 400 if quick else 4000))
    return out
