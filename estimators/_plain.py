"""Plain estimate trees: what ``Estimator.estimate()`` returns (lists, floats, ints,
bools, str, dicts), and the finiteness checks that keep NaN and Inf out of them."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np


def to_plain(obj: Any) -> Any:
    """numpy scalars/arrays, tuples and nested containers -> plain Python."""
    t = type(obj)
    if t is float or t is int or t is str or t is bool or obj is None:   # the common case
        return obj
    if t is list:
        return [to_plain(v) for v in obj]
    if t is np.ndarray:
        return obj.tolist()
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    for numpy_type, plain in _SCALARS:
        if isinstance(obj, numpy_type):
            return plain(obj)
    return obj


#: numpy scalar types and the plain type each becomes
_SCALARS: tuple[tuple[type, type], ...] = ((np.bool_, bool), (np.integer, int),
                                           (np.floating, float))


def all_finite(obj: Any) -> bool:
    """Fast check that a plain tree holds no NaN/Inf.

    A list of numbers is summed in C: a NaN or Inf makes the sum non-finite. A
    huge but finite list can overflow to Inf, which only sends the caller to
    the exact per-value check.
    """
    t = type(obj)
    if t is float:
        return obj - obj == 0.0
    if t is dict:
        for v in obj.values():
            tv = type(v)
            if tv is float:                 # inline: most values are plain floats
                if not v - v == 0.0:
                    return False
            elif (tv is dict or tv is list) and not all_finite(v):
                return False
        return True
    if t is list:
        if not obj:
            return True
        t0 = type(obj[0])
        if t0 is float or t0 is int:        # numbers: summed in C (no TypeError to raise)
            try:
                total = sum(obj)
            except TypeError:               # a mixed list
                pass
            else:
                return type(total) is not float or total - total == 0.0
        for v in obj:                       # nested lists, dicts, mixed
            if not all_finite(v):
                return False
        return True
    return True


def non_finite_paths(obj: Any, prefix: str = "") -> list[str]:
    """The paths (``a.b[2]``) of every NaN or Inf in a plain tree."""
    out: list[str] = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += non_finite_paths(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += non_finite_paths(v, f"{prefix}[{i}]")
    elif isinstance(obj, float) and not math.isfinite(obj):
        out.append(prefix)
    return out


def set_path(obj: Any, path: str, value: Any) -> None:
    """Set ``a.b[2]`` inside nested dicts/lists."""
    parts = re.findall(r"[^.\[\]]+|\[\d+\]", path)
    for part in parts[:-1]:
        obj = obj[int(part[1:-1])] if part.startswith("[") else obj[part]
    last = parts[-1]
    if last.startswith("["):
        obj[int(last[1:-1])] = value
    else:
        obj[last] = value
