"""Pictures of sessions' estimates as PNG files (``frisch plot``).

>>> from frisch.clients.plot import render_png
>>> render_png(list(client.get("plant/**", history=100).values()), "plant.png",
...            truth=[1.5, 1.2])                            # doctest: +SKIP
'simplex'

:func:`render_png` picks the natural view of the sessions (``auto``) or draws
the one asked for (:data:`VIEWS`); :func:`draw` does the same on a figure of
one's own. Bodies are what ``Client.get(keyexpr, history=N)`` returns per
name. matplotlib (the ``plot`` extra) is imported only when a figure is made:
:class:`PlotUnavailable` says how to install it.
"""

from ._common import (
    NothingToDraw,
    PlotError,
    PlotUnavailable,
    Series,
    new_figure,
    parse_size,
    save,
    series_of,
    truth_for,
)
from ._curve import draw_curve
from ._dynamic import draw_current, draw_series
from ._render import DEFAULT_DPI, DEFAULT_SIZE, VIEWS, choose_view, draw, render_png
from ._static import draw_bounds, draw_simplex, draw_volumes

__all__ = [
    "DEFAULT_DPI",
    "DEFAULT_SIZE",
    "VIEWS",
    "NothingToDraw",
    "PlotError",
    "PlotUnavailable",
    "Series",
    "choose_view",
    "draw",
    "draw_bounds",
    "draw_current",
    "draw_curve",
    "draw_series",
    "draw_simplex",
    "draw_volumes",
    "new_figure",
    "parse_size",
    "render_png",
    "save",
    "series_of",
    "truth_for",
]
