"""The admissible curve S(Σ) of the dynamic Frisch scheme in the noise plane.

Guidorzi, Diversi and Soverini, Part II, Theorem 1 and Example 1: every
admissible point P = (σ̃_y², σ̃_u²) of a sample covariance Σ_k lies on a convex
curve S(Σ_k) in the first quadrant; the true point P* lies on all of them and
the curves of larger k lie under those of smaller k (Theorem 2). The estimate
of ``frisch-dynamic`` carries ``curve = {"sigma_u": [...], "sigma_y": [...]}``
and the point its criterion chose (``sigma_y``, ``sigma_u``).

:func:`draw_curve` draws every session's latest curve with its chosen point,
earlier curves from the history faded (the curve settling as samples grow),
and P* from ``--truth``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._common import NothingToDraw, Series, as_array, colour, label_of

MAX_OLD_CURVES = 8


def curve_of(est: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """``(sigma_y, sigma_u)`` arrays of the curve (first input when MISO), or None."""
    curve = est.get("curve")
    if not isinstance(curve, dict):
        return None
    sy, su = as_array(curve.get("sigma_y")), as_array(curve.get("sigma_u"))
    if sy is None or su is None or sy.size < 2:
        return None
    if su.ndim == 2:
        su = su[:, 0]
    sy, su = sy.reshape(-1), su.reshape(-1)
    if sy.size != su.size:
        return None
    return sy, su


def chosen_point(est: dict[str, Any]) -> tuple[float, float] | None:
    sy, su = as_array(est.get("sigma_y")), as_array(est.get("sigma_u"))
    if sy is None or su is None or sy.size < 1 or su.size < 1:
        return None
    return float(sy.reshape(-1)[0]), float(su.reshape(-1)[0])


def _true_point(truth: Any) -> tuple[float, float] | None:
    if isinstance(truth, dict):
        sy, su = as_array(truth.get("sigma_y")), as_array(truth.get("sigma_u"))
        if sy is not None and su is not None and sy.size and su.size:
            return float(sy.reshape(-1)[0]), float(su.reshape(-1)[0])
        return None
    arr = as_array(truth)
    if arr is not None and arr.size >= 2:      # [.., sigma_y, sigma_u] (RFS eq. 51 layout)
        flat = arr.reshape(-1)
        return float(flat[-2]), float(flat[-1])
    return None


def draw_curve(fig: Any, series: Sequence[Series], *, truth: Any = None,
               title: str | None = None) -> None:
    """Every session's curve and chosen point; a zoom on P* beside it when P* is given."""
    with_curve = [s for s in series if curve_of(s.latest) is not None]
    if not with_curve:
        raise NothingToDraw("no admissible curve in these estimates (key 'curve'; "
                        "does the session's config ask for curve points?)")
    p_star = _true_point(truth)
    zoom = p_star is not None and p_star[0] > 0 and p_star[1] > 0
    axes = fig.subplots(1, 2, width_ratios=[3, 2]) if zoom else [fig.add_subplot(1, 1, 1)]
    for ax in axes:
        _draw_curves(ax, with_curve, p_star)
        ax.set_xlabel("output noise variance σ̃²_y")
        ax.grid(True, alpha=0.3)
    axes[0].set_xlim(left=0)
    axes[0].set_ylim(bottom=0)
    axes[0].set_ylabel("input noise variance σ̃²_u")
    if zoom:
        axes[1].set_xlim(0, 2 * p_star[0])
        axes[1].set_ylim(0, 2 * p_star[1])
        axes[1].set_title("near P*", fontsize="medium")
        from matplotlib.patches import Rectangle  # loaded with the figure

        axes[0].add_patch(Rectangle((0, 0), 2 * p_star[0], 2 * p_star[1], fill=False,
                                    edgecolor="grey", ls="--", lw=1.0))
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(3, len(labels)),
               fontsize="small")
    axes[0].set_title(title or "Admissible curve S(Σ) in the noise plane")


def _draw_curves(ax: Any, series: Sequence[Series], p_star: tuple[float, float] | None) -> None:
    multi = len(series) > 1
    same_kind = len({s.kind for s in series}) == 1
    for si, s in enumerate(series):
        col = colour(si)
        old = [] if multi else [e for e in s.estimates[:-1] if curve_of(e) is not None]
        step = max(1, len(old) // MAX_OLD_CURVES)
        picked = old[::-1][::step][:MAX_OLD_CURVES][::-1]
        for k, e in enumerate(picked):
            sy, su = curve_of(e)
            ax.plot(sy, su, color=col, lw=0.8, alpha=0.15 + 0.5 * (k + 1) / (len(picked) + 1),
                    label=f"earlier curves ({len(picked)})" if k == 0 and si == 0 else None)
        sy, su = curve_of(s.latest)
        samples = s.latest.get("samples")
        order = s.config.get("na")
        sym = f"S(Σ_{order})" if isinstance(order, int) else "S(Σ)"
        who = (s.name if same_kind else label_of(s, True)) if multi else s.kind
        ax.plot(sy, su, color=col, lw=2.0, label=f"{sym} {who}, {samples} samples")
        pt = chosen_point(s.latest)
        if pt is not None:
            crit = s.latest.get("criterion") or s.config.get("criterion") or "criterion"
            ax.plot(*pt, "o", color=col, ms=8, mec="black", zorder=5,
                    label=f"chosen point ({crit})" if si == 0 else None)
    if p_star is not None:
        ax.plot(*p_star, "*", color="#d62728", ms=14, mec="black", zorder=6,
                label="true noise variances P*")
