"""Unicode (or ASCII) sparklines for the terminal views.

>>> sparkline([1, 2, 3, 4, 5, 6, 7, 8])
'▁▂▃▄▅▆▇█'
>>> sparkline([1, None, 3], ascii=True)
'_?#'
"""

from __future__ import annotations

import math
from collections.abc import Iterable

BLOCKS = "▁▂▃▄▅▆▇█"
ASCII_LEVELS = "_.:-=+*#"
MISSING = {False: " ", True: "?"}


def _finite(v: object) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def sparkline(values: Iterable[object], width: int | None = None, *, ascii: bool = False,
              lo: float | None = None, hi: float | None = None) -> str:
    """One character per value (the last ``width`` values), scaled to [lo, hi].

    Missing or non-finite values are a blank (``?`` in ASCII mode); a constant
    series is drawn at mid height.
    """
    vals = [_finite(v) for v in values]
    if width is not None:
        vals = vals[-width:] if width > 0 else []
    levels = ASCII_LEVELS if ascii else BLOCKS
    nums = [v for v in vals if v is not None]
    if not nums:
        return MISSING[ascii] * len(vals)
    lo = min(nums) if lo is None else lo
    hi = max(nums) if hi is None else hi
    span = hi - lo
    top = len(levels) - 1
    out = []
    for v in vals:
        if v is None:
            out.append(MISSING[ascii] if ascii else " ")
        elif span <= 0:
            out.append(levels[top // 2])
        else:
            k = round((min(max(v, lo), hi) - lo) / span * top)
            out.append(levels[k])
    return "".join(out)
