"""Terminal views: estimate summaries, plain tables, sparklines and the ``frisch watch`` view.

Presentation only: everything here takes plain estimate dicts and
publication bodies (``{"name", "kind", "time", "estimate"}``) and returns text.
:class:`WatchState` is fed bodies and :func:`render_frame` is pure (state ->
text), so a frame can be rendered from recorded publications in tests.
"""

from ._format import (
    FLAG_KEYS,
    MAIN_KEYS,
    flags,
    fmt_number,
    main_value,
    render_table,
    summary,
)
from ._sparkline import ASCII_LEVELS, BLOCKS, sparkline
from ._watch import (
    WatchState,
    add_watch_arguments,
    chart_quantities,
    paint,
    pick,
    render_frame,
    run_watch,
)

__all__ = [
    "ASCII_LEVELS",
    "BLOCKS",
    "FLAG_KEYS",
    "MAIN_KEYS",
    "WatchState",
    "add_watch_arguments",
    "chart_quantities",
    "flags",
    "fmt_number",
    "main_value",
    "paint",
    "pick",
    "render_frame",
    "render_table",
    "run_watch",
    "sparkline",
    "summary",
]
