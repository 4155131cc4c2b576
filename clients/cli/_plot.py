"""``frisch plot``: fetch sessions' estimates and history, draw them as a PNG."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from frisch.clients.plot import (
    DEFAULT_DPI,
    DEFAULT_SIZE,
    VIEWS,
    PlotError,
    PlotUnavailable,
    parse_size,
    render_png,
)

from ._common import client_from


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


def add_plot_command(subparsers: Any, common: argparse.ArgumentParser) -> None:
    """``frisch plot KEYEXPR --out FILE.png``."""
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
