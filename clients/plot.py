"""``frisch plot``: the right picture of a session's estimate, as a PNG.

>>> from clients.plot import render_png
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

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

from .plot_common import (
    NothingToDraw,
    PlotError,
    PlotUnavailable,
    Series,
    check_bodies,
    common_axis,
    new_figure,
    parse_size,
    save,
    series_of,
)

VIEWS = ("auto", "simplex", "bounds", "volumes", "series", "curve", "current")
DEFAULT_SIZE = (1000, 700)
DEFAULT_DPI = 100.0


def choose_view(series: Sequence[Series]) -> str:
    """The natural picture of these sessions (see the module docstring)."""
    from .plot_curve import curve_of
    from .plot_static import vertices_of

    latest = [s.latest for s in series]
    if any(curve_of(e) is not None for e in latest):
        return "curve"
    if any(vertices_of(e) is not None or (e.get("lower") is not None and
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
    from . import plot_curve, plot_dynamic, plot_static

    if view == "simplex":
        plot_static.draw_simplex(fig, series, truth=truth, dims=dims, title=title)
    elif view == "bounds":
        plot_static.draw_bounds(fig, series, truth=truth, title=title, logx=logx)
    elif view == "volumes":
        plot_static.draw_volumes(fig, series, title=title, logx=logx)
    elif view == "curve":
        plot_curve.draw_curve(fig, series, truth=truth, title=title)
    elif view == "series":
        plot_dynamic.draw_series(fig, series, truth=truth, keys=keys, title=title, logx=logx)
    elif view == "current":
        plot_dynamic.draw_current(fig, series, truth=truth, keys=keys, title=title)
    else:
        raise PlotError(f"unknown view {view!r} (known: {', '.join(VIEWS)})")
    return view


def _draw_status(fig: Any, series: list[Series], why: str) -> None:
    """A text panel: each session's one-line summary (not ready yet, reason)."""
    from frisch.wire.summary import summary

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


# ------------------------------------------------------------------ CLI
def _parse_truth(text: str | None) -> Any:
    if text is None:
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--truth must be JSON (a list or an object), got {text!r}") from exc
    if not isinstance(value, (list, dict, int, float)) or isinstance(value, bool):
        raise ValueError("--truth must be a JSON list (e.g. [1.5,1.2]) or object "
                         '(e.g. {"theta": [-1.5,0.7,1,0.5], "sigma_y": 4})')
    return value


def _parse_dims(text: str) -> tuple[int, int]:
    try:
        i, j = (int(v) - 1 for v in text.split(","))
    except ValueError:
        raise ValueError(f"--dims expects two 1-based parameter indices I,J; got {text!r}") \
            from None
    return i, j


def cmd_plot(args: argparse.Namespace) -> int:
    from .cli import client_from

    truth = _parse_truth(args.truth)
    size = parse_size(args.size)
    dims = _parse_dims(args.dims)
    keys = [k for k in args.keys.split(",") if k] if args.keys else None
    with client_from(args) as c:
        got = c.get(args.keyexpr, history=args.history)
        if not got:
            print(f"frisch: no session matches {args.keyexpr!r}", file=sys.stderr)
            return 1
        try:                                   # configs name theta's a/b components
            configs = c.config(args.keyexpr)
        except Exception:
            configs = {}
    totals = set(args.total or [])
    missing = totals - set(got)
    if missing:
        print(f"frisch: --total {', '.join(sorted(missing))}: not among the sessions matching "
              f"{args.keyexpr!r}", file=sys.stderr)
        return 1
    bodies = [{**body, "config": (configs.get(name) or {}).get("config", {}),
               **({"role": "total"} if name in totals else {})}
              for name, body in got.items()]
    try:
        view = render_png(bodies, args.out, view=args.view, truth=truth, size=size,
                          dpi=args.dpi, dims=dims, keys=keys, title=args.title,
                          logx=args.logx)
    except PlotUnavailable as exc:
        print(f"frisch: {exc}", file=sys.stderr)
        return 3
    except PlotError as exc:
        print(f"frisch: cannot draw {args.keyexpr!r}: {exc}", file=sys.stderr)
        return 1
    names = ", ".join(sorted(got))
    points = sum(len(b.get("history") or []) for b in bodies)
    print(f"wrote {args.out} ({size[0]}x{size[1]} px, view {view}; {names}; "
          f"{points} history points)")
    return 0


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    """Add ``frisch plot`` to the CLI (called by :mod:`clients.cli`)."""
    s = subparsers.add_parser(
        "plot", parents=[common], help="draw a session's estimate as a PNG (needs matplotlib)",
        description="Draw the estimate(s) of the sessions matching KEYEXPR: the simplex and "
                    "box of static kinds, bounds/volumes over time, parameters and noise "
                    "variances over time (several sessions overlaid), or the admissible curve "
                    "of frisch-dynamic. Needs the plot extra: pip install 'frisch-eiv[plot]'.")
    s.add_argument("keyexpr", help="session name or key expression (several sessions are "
                                   "drawn on one figure)")
    s.add_argument("--out", "-o", required=True, metavar="FILE.png", help="PNG to write")
    s.add_argument("--history", type=int, default=100, metavar="N",
                   help="use the session's last N published estimates (100; 0: current only)")
    s.add_argument("--view", choices=VIEWS, default="auto", help="picture to draw (auto)")
    s.add_argument("--truth", metavar="JSON",
                   help="true values: a list (main parameters, then noise variances, e.g. "
                        '[1.5,1.2]) or an object ({"theta": [...], "sigma_u": 1})')
    s.add_argument("--size", default=f"{DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}", metavar="WxH",
                   help="image size in pixels (1000x700)")
    s.add_argument("--dpi", type=float, default=DEFAULT_DPI,
                   help="dots per inch: text and line scale (100)")
    s.add_argument("--dims", default="1,2", metavar="I,J",
                   help="simplex view: the two parameters to project on when n - 1 > 2 (1,2)")
    s.add_argument("--keys", metavar="K1,K2",
                   help="series/current views: estimate keys to draw (default: main key and "
                        "noise variances)")
    s.add_argument("--total", action="append", metavar="NAME",
                   help="simplex view: draw session NAME as the total simplex (e.g. a bbrf "
                        "session whose single window holds all rows); repeatable")
    s.add_argument("--logx", action="store_true",
                   help="bounds/volumes/series views: logarithmic x axis")
    s.add_argument("--title", help="figure title")
    s.set_defaults(func=cmd_plot)

    from .watch_view import extend_watch_parser

    extend_watch_parser(subparsers)       # the live view's flags: --spark, --chart, ...
