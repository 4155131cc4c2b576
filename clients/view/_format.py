"""Terminal formatting of estimates: numbers, one-line summaries, flags, plain tables.

Shared by ``frisch get``, ``frisch watch``, the loadgen report and the plots'
status panel.

>>> fmt_number([1.23456789, 2.0, None])
'[1.235, 2, None]'
>>> summary({"samples": 40, "center": [1.5, 1.2], "empty": True})
'samples=40  center=[1.5, 1.2]  EMPTY'
>>> print(render_table(("name", "kind"), [("a", "bbrf"), ("plant/b", "rfs")]))
name     kind
-------  ----
a        bbrf
plant/b  rfs
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

# The estimate key that carries each family's main point estimate, in order of preference.
MAIN_KEYS = ("center", "theta", "alpha", "a", "h1", "u_hat")
FLAG_KEYS = ("empty", "maxcor_one", "identifiable", "ready")


def fmt_number(x: Any, digits: int = 4) -> str:
    """A value as short text: floats to ``digits`` significant digits, lists to 8 items."""
    if isinstance(x, bool) or x is None:
        return str(x)
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    if isinstance(x, list):
        return "[" + ", ".join(fmt_number(v, digits) for v in x[:8]) + \
            (", …" if len(x) > 8 else "") + "]"
    return str(x)


def main_value(est: dict[str, Any]) -> tuple[str, Any]:
    """``(key, value)`` of the estimate's main point estimate (``("", None)`` if none)."""
    for key in MAIN_KEYS:
        if key in est and est[key] is not None:
            return key, est[key]
    return "", None


def flags(est: dict[str, Any]) -> list[str]:
    """What a reader should notice: ``EMPTY``, ``unidentifiable``, stream errors, ..."""
    out = []
    if est.get("ready") is False:
        out.append("not-ready")
    if est.get("empty"):
        out.append("EMPTY")
    if est.get("maxcor_one") is False:
        out.append("maxcor>1")
    if est.get("identifiable") is False:
        out.append("unidentifiable")
    out += [f for f in est.get("flags", []) if isinstance(f, str)][:4]
    stream = est.get("stream") or {}
    if stream.get("errors"):
        out.append(f"errors={stream['errors']}")
    if stream.get("missing"):
        out.append(f"missing={stream['missing']}")
    return out


def summary(est: dict[str, Any]) -> str:
    """One line: samples, main estimate, volumes / noise, then flags or why not ready."""
    key, value = main_value(est)
    parts = [f"samples={est.get('samples', 0)}"]
    if key:
        parts.append(f"{key}={fmt_number(value)}")
    for extra in ("box_volume", "sigma_u", "sigma_y", "distance"):
        if est.get(extra) is not None:
            parts.append(f"{extra}={fmt_number(est[extra])}")
    fl = flags(est)
    if est.get("ready") is False and est.get("reason"):
        parts.append(f"({est['reason']})")
    elif fl:
        parts.append(" ".join(fl))
    return "  ".join(parts)


def render_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """Left-aligned columns under a dashed rule, two spaces apart."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
             for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
