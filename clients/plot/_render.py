"""``frisch plot``: the right picture of a session's estimate, as a PNG.

>>> from frisch.clients.plot import render_png
>>> render_png([{"name": "a", "kind": "bbrf", "estimate": est, "history": hist}],
...            "box.png", truth=[1.5, 1.2])                 # doctest: +SKIP

Views (``--view``, default ``auto``):

``simplex``  static kinds: simplex, solution box, window simplices, truth (BBRF Fig. 2)
``bounds``   lower/upper bounds over the iterations (BBRF Fig. 3)
``volumes``  box / window simplex / total simplex volumes, log scale (BBRF Fig. 4)
``series``   parameters and noise variances over time, sessions overlaid (RFS Fig. 2);
             the generic picture of any kind (its main estimate key)
``curve``    the admissible curve S(Σ) in the noise plane with the chosen point
             (``frisch-dynamic``; slides Part II, Example 1)
``current``  bars of the current estimate (what ``series`` falls back to without history)

``auto`` picks ``curve`` when the estimate carries a curve, ``simplex`` when it
carries vertices or bounds, else ``series`` (``current`` with fewer than two
estimates); when that view finds nothing numeric (a session not ready yet) it
draws a text panel with each session's summary instead (view ``status``).
Plotting functions take plain bodies as returned by
``Client.get(keyexpr, history=N)``; matplotlib is imported lazily (Agg canvas).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

from frisch.clients.view import summary

from . import _curve, _dynamic, _static
from ._common import (
    NothingToDraw,
    PlotError,
    Series,
    check_bodies,
    common_axis,
    new_figure,
    save,
    series_of,
)

VIEWS = ("auto", "simplex", "bounds", "volumes", "series", "curve", "current")
DEFAULT_SIZE = (1000, 700)
DEFAULT_DPI = 100.0


def choose_view(series: Sequence[Series]) -> str:
    """The natural picture of these sessions (see the module docstring)."""
    latest = [s.latest for s in series]
    if any(_curve.curve_of(e) is not None for e in latest):
        return "curve"
    if any(_static.vertices_of(e) is not None or (e.get("lower") is not None and
                                                  e.get("upper") is not None) for e in latest):
        return "simplex"
    if all(len(s.x) < 2 for s in series):
        return "current"
    return "series"


def draw(fig: Any, bodies: Sequence[dict[str, Any]], *, view: str = "auto", truth: Any = None,
         dims: tuple[int, int] = (0, 1), keys: Sequence[str] | None = None,
         title: str | None = None, logx: bool = False) -> str:
    """Draw ``bodies`` on ``fig``; returns the view used (``status``: a text panel)."""
    series = common_axis([series_of(b) for b in check_bodies(bodies)])
    if view == "auto":
        try:
            return _draw_view(fig, series, choose_view(series), truth=truth, dims=dims,
                              keys=keys, title=title, logx=logx)
        except NothingToDraw as exc:        # nothing numeric yet: say why, in the picture
            fig.clear()
            _draw_status(fig, series, str(exc))
            return "status"
    return _draw_view(fig, series, view, truth=truth, dims=dims, keys=keys, title=title,
                      logx=logx)


def _draw_view(fig: Any, series: list[Series], view: str, *, truth: Any,
               dims: tuple[int, int], keys: Sequence[str] | None, title: str | None,
               logx: bool) -> str:
    if view == "simplex":
        _static.draw_simplex(fig, series, truth=truth, dims=dims, title=title)
    elif view == "bounds":
        _static.draw_bounds(fig, series, truth=truth, title=title, logx=logx)
    elif view == "volumes":
        _static.draw_volumes(fig, series, title=title, logx=logx)
    elif view == "curve":
        _curve.draw_curve(fig, series, truth=truth, title=title)
    elif view == "series":
        _dynamic.draw_series(fig, series, truth=truth, keys=keys, title=title, logx=logx)
    elif view == "current":
        _dynamic.draw_current(fig, series, truth=truth, keys=keys, title=title)
    else:
        raise PlotError(f"unknown view {view!r} (known: {', '.join(VIEWS)})")
    return view


def _draw_status(fig: Any, series: list[Series], why: str) -> None:
    """A text panel: each session's one-line summary (not ready yet, reason)."""
    ax = fig.add_subplot(1, 1, 1)
    ax.axis("off")
    lines = [f"{s.name} ({s.kind}): {summary(s.latest)}" for s in series]
    ax.text(0.02, 0.98, "\n".join([*lines, "", f"nothing to draw yet: {why}"]),
            va="top", ha="left", family="monospace", fontsize="small", wrap=True)


def render_png(bodies: Sequence[dict[str, Any]], out: str | Path | IO[bytes], *,
               view: str = "auto", truth: Any = None,
               size: tuple[int, int] = DEFAULT_SIZE, dpi: float = DEFAULT_DPI,
               dims: tuple[int, int] = (0, 1), keys: Sequence[str] | None = None,
               title: str | None = None, logx: bool = False) -> str:
    """Write a PNG of exactly ``size`` pixels; returns the view used."""
    fig = new_figure(size, dpi)
    used = draw(fig, bodies, view=view, truth=truth, dims=dims, keys=keys, title=title,
                logx=logx)
    save(fig, out, dpi)
    return used
