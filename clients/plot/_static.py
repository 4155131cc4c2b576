"""Pictures of static Frisch-scheme sessions (kinds ``frisch``, ``bbrf``).

* :func:`draw_simplex` — BBRF paper Fig. 2: the solution box, the total simplex,
  the window simplices of past iterations and the true parameters, in the
  parameter plane (a 2-D projection on ``dims`` when n - 1 > 2).
* :func:`draw_bounds` — Fig. 3: lower/upper solution bounds against the iteration.
* :func:`draw_volumes` — Fig. 4: the measure of the solution box, of each
  window simplex and of the total simplex (log scale).

Every function takes plain session bodies (see :class:`frisch.clients.plot.Series`)
and draws on a matplotlib figure; none imports matplotlib itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._common import (
    NothingToDraw,
    PlotError,
    Series,
    as_array,
    colour,
    label_of,
    log_axis,
    param_labels,
    truth_for,
)

BOX_BLUE = "#08306b"       # solution box (paper: dark blue)
SIMPLEX_BLUE = "#9ecae1"   # total simplex (paper: light blue)
WINDOW_ORANGE = "#fd8d3c"  # simplices of single iterations (paper: orange)
TRUTH_RED = "#d62728"
MAX_WINDOW_SIMPLICES = 40


def is_windowed(s: Series) -> bool:
    """A recursive (BBRF-like) session: its vertices are one window's simplex.

    A body marked ``"role": "total"`` is not: its simplex is drawn as the total
    simplex (e.g. a ``bbrf`` session whose single window of m = all rows holds
    every sample with the known noise added, as BBRF Sec. IV computes it).
    """
    return s.has("windows") and s.role != "total"


def hull(points: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points (Andrew's monotone chain), counter-clockwise."""
    pts = sorted({(float(p[0]), float(p[1])) for p in points})
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def vertices_of(est: dict[str, Any], key: str = "vertices") -> np.ndarray | None:
    """The simplex vertices as an ``(n, n-1)`` array (one vertex per row), or None."""
    v = as_array(est.get(key))
    if v is None or v.ndim != 2 or v.size == 0 or not np.isfinite(v).all():
        return None
    return v


def _box(est: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    lo, up = as_array(est.get("lower")), as_array(est.get("upper"))
    if lo is None or up is None or lo.shape != up.shape or lo.ndim != 1:
        return None
    if not (np.isfinite(lo).all() and np.isfinite(up).all()):
        return None
    return lo, up


def draw_simplex(fig: Any, series: Sequence[Series], *, truth: Any = None,
                 dims: tuple[int, int] = (0, 1), title: str | None = None) -> None:
    """Simplices, boxes and centres of every session on one parameter plane."""
    d = _dimension(series)
    if d is None:
        raise NothingToDraw("no simplex or bounds in these estimates (vertices / lower, upper)")
    ax = fig.add_subplot(1, 1, 1)
    if d == 1:
        _draw_intervals(ax, series, truth)
        ax.set_title(title or "Frisch scheme solution intervals")
        return
    i, j = dims
    if not (0 <= i < d and 0 <= j < d and i != j):
        raise PlotError(f"--dims {i},{j} out of range for {d} parameters")
    multi = len(series) > 1
    any_windowed = any(is_windowed(s) for s in series)
    core: list[np.ndarray] = []        # points the view must show
    spread: list[np.ndarray] = []      # window-simplex vertices (outliers may be clipped)
    for si, s in enumerate(series):
        est = s.latest
        windowed = is_windowed(s)
        tag = f"{s.name}: " if multi else ""
        total = vertices_of(est, "total_vertices")
        if total is not None:
            poly = hull(total[:, [i, j]])
            core.append(poly)
            ax.fill(poly[:, 0], poly[:, 1], facecolor=SIMPLEX_BLUE, edgecolor="#3182bd",
                    alpha=0.6, lw=1.2, zorder=2, label=f"{tag}total simplex")
        if windowed:
            history = [e for e in s.estimates if vertices_of(e) is not None]
            step = max(1, len(history) // MAX_WINDOW_SIMPLICES)
            for k, e in enumerate(history[::step]):
                poly = hull(vertices_of(e)[:, [i, j]])
                spread.append(poly)
                ax.fill(poly[:, 0], poly[:, 1], facecolor="none", edgecolor=WINDOW_ORANGE,
                        lw=0.8, alpha=0.7, zorder=1,
                        label=f"{tag}window simplices" if k == 0 else None)
        else:
            v = vertices_of(est)
            if v is not None:
                poly = hull(v[:, [i, j]])
                core.append(poly)
                ax.fill(poly[:, 0], poly[:, 1], facecolor=SIMPLEX_BLUE, edgecolor="#3182bd",
                        alpha=0.6, lw=1.2, zorder=2, label=f"{tag}total simplex")
                ax.plot(v[:, i], v[:, j], "o", color="#3182bd", ms=3, zorder=2)
        box = _box(est)
        if box is not None:
            lo, up = box
            core.append(np.array([[lo[i], lo[j]], [up[i], up[j]]]))
            if windowed and (lo > up).any():
                ax.plot([], [], " ", label=f"{tag}solution box EMPTY (lower > upper)")
            elif windowed:
                ax.add_patch(_rect(fig, lo, up, i, j, face=BOX_BLUE, alpha=0.85,
                                   label=f"{tag}solution box"))
            elif not any_windowed:
                ax.add_patch(_rect(fig, lo, up, i, j, face="none", alpha=1.0,
                                   label=f"{tag}bounding box", edge="#3182bd", ls="--"))
        c = as_array(est.get("center"))
        if c is not None and c.shape == (d,) and s.role != "total":
            ax.plot(c[i], c[j], "X", color="white", mec="black", ms=8, mew=1.0, zorder=4,
                    label=f"{tag}centre" if not multi or si == 0 else None)
    t = truth_for(truth, "center", d)
    if t is not None:
        core.append(np.array([[t[i], t[j]]]))
        ax.plot(t[i], t[j], "o", color=TRUTH_RED, ms=7, zorder=5, label="true parameters")
    labels = param_labels("center", d)
    ax.set_xlabel(labels[i])
    ax.set_ylabel(labels[j])
    proj = f" (projection on {labels[i]}, {labels[j]} of {d})" if d > 2 else ""
    ax.set_title(title or f"Frisch scheme solution set{proj}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    _limits(ax, core, spread)


def _limits(ax: Any, core: list[np.ndarray], spread: list[np.ndarray]) -> None:
    """Show every core point and the 5-95 % range of the window simplices, padded.

    A few ill-conditioned windows have far-away vertices; letting them set the
    scale would shrink the solution box to a dot.
    """
    pts = [p for p in core if p.size]
    if spread:
        allv = np.vstack(spread)
        pts.append(np.quantile(allv, [0.05, 0.95], axis=0))
    if not pts:
        return
    allp = np.vstack(pts)
    allp = allp[np.isfinite(allp).all(axis=1)]
    if not allp.size:
        return
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = np.maximum(0.12 * (hi - lo), 1e-6 * np.maximum(1.0, np.abs(hi)))
    ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
    ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])


def _rect(fig: Any, lo: np.ndarray, up: np.ndarray, i: int, j: int, *, face: str,
          alpha: float, label: str, edge: str | None = None, ls: str = "-") -> Any:
    from matplotlib.patches import Rectangle  # matplotlib is already loaded by new_figure

    return Rectangle((lo[i], lo[j]), up[i] - lo[i], up[j] - lo[j], facecolor=face,
                     edgecolor=edge or face, alpha=alpha, lw=1.5, ls=ls, label=label, zorder=3)


def _dimension(series: Sequence[Series]) -> int | None:
    for s in series:
        v = vertices_of(s.latest)
        if v is not None:
            return int(v.shape[1])
        box = _box(s.latest)
        if box is not None:
            return int(box[0].size)
    return None


def _draw_intervals(ax: Any, series: Sequence[Series], truth: Any) -> None:
    for si, s in enumerate(series):
        box = _box(s.latest)
        if box is None:
            continue
        ax.plot([box[0][0], box[1][0]], [si, si], lw=6, color=colour(si),
                solid_capstyle="butt", label=label_of(s, True))
    t = truth_for(truth, "center", 1)
    if t is not None:
        ax.axvline(t[0], color=TRUTH_RED, label="true parameter")
    ax.set_yticks([])
    ax.set_xlabel("α1")
    ax.legend(loc="best", fontsize="small")


def draw_bounds(fig: Any, series: Sequence[Series], *, truth: Any = None,
                title: str | None = None, max_panels: int = 6, logx: bool = False) -> None:
    """Lower/upper solution bounds of each parameter against the iteration."""
    with_bounds = [s for s in series if s.has("lower") and s.has("upper")
                   and s.role != "total"]
    if not with_bounds:
        raise NothingToDraw("no lower/upper bounds in these estimates")
    d = with_bounds[0].values("lower").shape[1]
    shown = min(d, max_panels)
    axes = fig.subplots(shown, 1, sharex=True, squeeze=False)[:, 0]
    multi = len(with_bounds) > 1
    labels = param_labels("lower", d)
    for p, ax in enumerate(axes):
        for si, s in enumerate(with_bounds):
            lo, up = s.values("lower"), s.values("upper")
            if lo.shape[1] <= p:
                continue
            tag = f"{s.name} " if multi else ""
            c_up = colour(si) if multi else colour(0)
            c_lo = colour(si) if multi else colour(1)
            ax.plot(s.x, up[:, p], color=c_up, lw=1.4, drawstyle="steps-post",
                    label=f"{tag}upper μ")
            ax.plot(s.x, lo[:, p], color=c_lo, lw=1.4, ls="-" if not multi else "--",
                    drawstyle="steps-post", label=f"{tag}lower γ")
            if not multi:
                ax.fill_between(s.x, lo[:, p], up[:, p], step="post", color=colour(0),
                                alpha=0.12)
        t = truth_for(truth, "lower", d)
        if t is not None:
            ax.axhline(t[p], color="black", ls=":", lw=1.2, label="true value")
        ax.set_ylabel(labels[p])
        ax.grid(True, alpha=0.3)
        if p == 0:
            ax.legend(loc="best", fontsize="small", ncol=2)
    axes[-1].set_xlabel(with_bounds[0].xlabel)
    if logx:
        log_axis(axes[-1], with_bounds)
    more = f" (first {shown} of {d})" if shown < d else ""
    axes[0].set_title(title or f"Solution bounds{more}")


def draw_volumes(fig: Any, series: Sequence[Series], *, title: str | None = None,
                 logx: bool = False) -> None:
    """Measures of the solution box, the window simplices and the total simplex."""
    ax = fig.add_subplot(1, 1, 1)
    drew = False
    windowed = [s for s in series if is_windowed(s)]
    multi = len(windowed) > 1
    for si, s in enumerate(windowed):
        tag = f"{s.name} " if multi else ""
        for key, col, lab in (("simplex_volume", colour(0), "λ_k window simplex"),
                              ("box_volume", colour(1), "λ_sol solution box")):
            if s.has(key):
                y = _positive(s.values(key)[:, 0])
                ax.plot(s.x, y, color=col if not multi else colour(si),
                        ls="-" if key == "box_volume" else ":", lw=1.4, label=tag + lab)
                drew = True
        if s.has("total_simplex_volume"):
            ax.plot(s.x, _positive(s.values("total_simplex_volume")[:, 0]), color="black",
                    ls="--", lw=1.2, label=f"{tag}λ_tot total simplex")
            drew = True
    has_total = any(s.has("total_simplex_volume") for s in windowed)
    for s in series:
        if is_windowed(s) or not s.has("simplex_volume"):
            continue
        tag = f" {s.name}" if len(series) > 2 else ""
        if has_total:
            continue
        if windowed:
            vol = float(s.values("simplex_volume")[-1, 0])
            if vol > 0:
                ax.axhline(vol, color="black", ls="--", lw=1.2, label=f"λ_tot total simplex{tag}")
                drew = True
        else:
            ax.plot(s.x, _positive(s.values("simplex_volume")[:, 0]), color="black", lw=1.4,
                    label=f"simplex volume {s.name}")
            if s.has("box_volume"):
                ax.plot(s.x, _positive(s.values("box_volume")[:, 0]), color=colour(1),
                        ls="--", lw=1.2, label=f"bounding-box volume {s.name}")
            drew = True
    if not drew:
        raise NothingToDraw("no box_volume / simplex_volume in these estimates")
    ax.set_yscale("log")
    ax.set_xlabel((windowed or list(series))[0].xlabel)
    if logx:
        log_axis(ax, windowed or list(series))
    ax.set_ylabel("measure (volume)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    ax.set_title(title or "Volumes of the solution sets")


def _positive(y: np.ndarray) -> np.ndarray:
    y = np.array(y, dtype=float)
    y[~(y > 0)] = np.nan
    return y
