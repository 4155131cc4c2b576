"""Time-evolution pictures: parameters and noise variances against samples.

* :func:`draw_series` — RFS paper Fig. 2: one panel per component of the main
  parameter vector (θ = a1.., b1..) and per noise variance, every session
  overlaid (offline Frisch, RAFS, RFS, RLS on the same data), truth dashed. A
  session with a single estimate among others with a history (an offline
  solution fed all its data at once) is drawn as a horizontal line.
  This is also the generic picture of any kind: its main estimate key (see
  :data:`frisch.clients.view.MAIN_KEYS`) and scalar noise keys over its history.
* :func:`draw_current` — a bar chart of the current estimate when there is no
  history to draw a time evolution from.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from frisch.clients.view import main_value

from ._common import (
    COMPANION_KEYS,
    NOISE_KEYS,
    NothingToDraw,
    Series,
    as_array,
    colour,
    is_number,
    label_of,
    log_axis,
    param_labels,
    truth_for,
)

# Numeric keys that are bookkeeping, not estimates.
SKIP_KEYS = {"samples", "regressors", "stream_samples", "windows", "windows_rejected", "n_eff",
             "time", "version"}
MAX_PANELS = 12


def series_keys(series: Sequence[Series], keys: Sequence[str] | None = None
                ) -> list[tuple[str, int]]:
    """``[(key, component)]`` panels to draw: the main vector, then noise variances."""
    if keys:
        chosen = list(keys)
    else:
        chosen = []
        for s in series:
            main, _ = main_value(s.latest)
            for key in (main, *COMPANION_KEYS.get(main, ())):
                if key and key not in chosen and s.has(key):
                    chosen.append(key)
        for key in NOISE_KEYS:
            if any(s.has(key) and _small(s.latest.get(key)) for s in series):
                chosen.append(key)
        if not chosen:
            chosen = _numeric_keys(series[0].latest)[:6]
    panels: list[tuple[str, int]] = []
    for key in chosen:
        d = max((s.values(key).shape[1] for s in series if s.has(key)), default=0)
        panels += [(key, c) for c in range(d)]
    if not panels:
        raise NothingToDraw("no numeric estimate to draw over time")
    return panels[:MAX_PANELS]


def _small(value: Any) -> bool:
    """A number or a short list of numbers (a noise variance per input / variable)."""
    if isinstance(value, list):
        return 0 < len(value) <= 8 and all(is_number(v) for v in value)
    return is_number(value)


def _numeric_keys(est: dict[str, Any]) -> list[str]:
    out = []
    for key, value in sorted(est.items()):
        arr = as_array(value)
        if key in SKIP_KEYS or arr is None or arr.ndim > 1 or arr.size == 0 or arr.size > 8:
            continue
        out.append(key)
    return out


def _grid(n: int) -> tuple[int, int]:
    cols = 1 if n == 1 else 2 if n <= 4 else 3
    return math.ceil(n / cols), cols


def draw_series(fig: Any, series: Sequence[Series], *, truth: Any = None,
                keys: Sequence[str] | None = None, title: str | None = None,
                logx: bool = False) -> None:
    """One panel per estimated quantity; every session overlaid on each panel."""
    panels = series_keys(series, keys)
    rows, cols = _grid(len(panels))
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False).reshape(-1)
    multi = len(series) > 1
    long_axis = any(len(s.x) > 1 for s in series)
    for ax, (key, comp) in zip(axes, panels, strict=False):
        d = max(s.values(key).shape[1] for s in series if s.has(key))
        for si, s in enumerate(series):
            if not s.has(key):
                continue
            y = s.values(key)
            if y.shape[1] <= comp:
                continue
            if len(s.x) == 1 and long_axis:         # an offline solution: one estimate
                ax.axhline(y[0, comp], color=colour(si), ls="-.", lw=1.3,
                           label=f"{label_of(s, multi)}, {int(s.x[0])} samples")
                continue
            style = "-" if len(s.x) > 1 else "o"
            ax.plot(s.x, y[:, comp], style, color=colour(si), lw=1.3, ms=4,
                    label=label_of(s, multi))
        t = truth_for(truth, key, d, series)
        if t is not None and comp < t.size:
            ax.axhline(t[comp], color="black", ls="--", lw=1.0, label="true value")
        ref = next(s for s in series if s.has(key))
        ax.set_title(param_labels(key, d, ref.config, ref.latest)[comp], fontsize="medium")
        ax.grid(True, alpha=0.3)
        _robust_ylim(ax, series, key, comp, t)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    for idx in range(len(panels)):
        if idx + cols >= len(panels):     # the lowest visible panel of its column
            axes[idx].set_xlabel(series[0].xlabel)
            axes[idx].xaxis.set_tick_params(labelbottom=True)
    if logx:
        log_axis(axes[0], series)
    if multi:       # below the panels, where it hides no curve
        seen: dict[str, Any] = {}
        for ax in axes[:len(panels)]:
            for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
                seen.setdefault(label, handle)
        fig.legend(list(seen.values()), list(seen), loc="outside lower center",
                   ncol=min(3, len(seen)), fontsize="small")
    else:
        axes[0].legend(loc="best", fontsize="small")
    names = ", ".join(sorted({s.kind for s in series}))
    fig.suptitle(title or f"Estimates over time ({names})")


def _robust_ylim(ax: Any, series: Sequence[Series], key: str, comp: int,
                 truth: np.ndarray | None) -> None:
    """Clip start-up transients (RLS with a large P0, a first guess far off).

    The panel shows the 2-98 % range of every value drawn plus the truth, padded;
    left alone when nothing would be clipped.
    """
    vals = [s.values(key)[:, comp] for s in series
            if s.has(key) and s.values(key).shape[1] > comp]
    allv = np.concatenate(vals) if vals else np.array([])
    allv = allv[np.isfinite(allv)]
    if allv.size < 10:
        return
    lo, hi = np.percentile(allv, [2, 98])
    if truth is not None and comp < truth.size:
        lo, hi = min(lo, truth[comp]), max(hi, truth[comp])
    if allv.min() >= lo and allv.max() <= hi:
        return
    pad = 0.15 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
    ax.set_ylim(lo - pad, hi + pad)


def draw_current(fig: Any, series: Sequence[Series], *, truth: Any = None,
                 keys: Sequence[str] | None = None, title: str | None = None) -> None:
    """Bars of the current estimate's components (no history to draw a trend)."""
    panels = series_keys(series, keys)
    labels: list[str] = []
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / len(series)
    for si, s in enumerate(series):
        vals = []
        for key, comp in panels:
            y = s.values(key)[-1] if s.has(key) else np.array([])
            vals.append(float(y[comp]) if comp < y.size else np.nan)
        xs = np.arange(len(panels)) + si * width - 0.4 + width / 2
        ax.bar(xs, vals, width=width, color=colour(si), label=label_of(s, len(series) > 1))
    for key, comp in panels:
        d = max(s.values(key).shape[1] for s in series if s.has(key))
        labels.append(param_labels(key, d, series[0].config, series[0].latest)[comp])
        t = truth_for(truth, key, d, series)
        if t is not None and comp < t.size:
            k = len(labels) - 1
            ax.plot([k - 0.45, k + 0.45], [t[comp]] * 2, color="black", ls="--", lw=1.2,
                    label="true value" if k == 0 else None)
    ax.set_xticks(np.arange(len(panels)), labels, rotation=30 if len(panels) > 6 else 0)
    ax.axhline(0, color="grey", lw=0.6)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    samples = series[0].latest.get("samples")
    ax.set_title(title or f"Current estimate ({series[0].kind}, {samples} samples)")
