"""One-line summaries of an estimate, for ``frischd --demo`` (``service/demo.py``) only.

Terminal formatting is presentation, not wire format: the clients use
:mod:`frisch.clients.view` (the same functions). This module goes once the
demo no longer imports it (the service cannot import ``clients``).
"""

from __future__ import annotations

from typing import Any

# The estimate key that carries each family's main point estimate, in order of preference.
MAIN_KEYS = ("center", "theta", "alpha", "a", "h1", "u_hat")
FLAG_KEYS = ("empty", "maxcor_one", "identifiable", "ready")


def fmt_number(x: Any, digits: int = 4) -> str:
    if isinstance(x, bool) or x is None:
        return str(x)
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    if isinstance(x, list):
        return "[" + ", ".join(fmt_number(v, digits) for v in x[:8]) + \
            (", …" if len(x) > 8 else "") + "]"
    return str(x)


def main_value(est: dict[str, Any]) -> tuple[str, Any]:
    for key in MAIN_KEYS:
        if key in est and est[key] is not None:
            return key, est[key]
    return "", None


def flags(est: dict[str, Any]) -> list[str]:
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
