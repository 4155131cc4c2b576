"""Input checks shared by every family: rows, config values and row magnitudes.

Every kind validates its config with ``check_int`` / ``check_float`` /
``check_bool`` / ``check_choice`` (each raises :class:`ConfigError` naming the
parameter) and its rows with ``check_rows`` (called by ``Estimator.update``) and,
where sums of products of rows could overflow, ``check_magnitude``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._errors import ConfigError, RowsError


def check_rows(rows: Any, width: int) -> np.ndarray:
    """Validate a batch: 2-D, ``width`` columns, at least one row, all finite.

    Returns a C-contiguous float64 array (a copy only when needed).
    """
    try:
        x = np.asarray(rows, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise RowsError(f"rows are not a numeric array: {exc}", code="bad_shape") from None
    if x.ndim != 2:
        raise RowsError(f"rows must be 2-D (one row per time step), got {x.ndim}-D",
                        code="bad_shape")
    if x.shape[0] == 0:
        raise RowsError("empty batch", code="empty_batch")
    if x.shape[1] != width:
        raise RowsError(f"rows must have {width} columns, got {x.shape[1]}", code="bad_width")
    if not np.isfinite(x).all():
        raise RowsError("rows contain NaN or Inf", code="non_finite")
    return np.ascontiguousarray(x)


def check_batch(rows: Any, width: int, limit: float, kind: str = "") -> np.ndarray:
    """:func:`check_rows` then :func:`check_magnitude`: the same result and errors, cheaper.

    A batch whose largest and smallest entries are finite and within ``limit``
    holds no NaN (``max`` propagates it) and no Inf, so the usual case costs
    two reductions instead of four; any other batch goes through both checks,
    which raise what they always raised (``non_finite`` before ``degenerate``).
    """
    if (type(rows) is np.ndarray and rows.dtype == np.float64 and rows.ndim == 2
            and rows.shape[0] and rows.shape[1] == width):
        x = rows if rows.flags.c_contiguous else np.ascontiguousarray(rows)
    else:
        x = check_rows(rows, width)            # converts, or raises
    hi = float(np.maximum.reduce(x, axis=None))
    lo = float(np.minimum.reduce(x, axis=None))
    if not (math.isfinite(hi) and math.isfinite(lo) and hi <= limit and lo >= -limit):
        x = check_rows(x, width)
        check_magnitude(x, limit, kind)
    return x


def check_int(param: str, value: Any, *, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ConfigError(param, f"must be an integer, got {value!r}")
    value = int(value)
    if lo is not None and value < lo:
        raise ConfigError(param, f"must be >= {lo}, got {value}")
    if hi is not None and value > hi:
        raise ConfigError(param, f"must be <= {hi}, got {value}")
    return value


def check_float(param: str, value: Any, *, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False, hi_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(param, f"must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(param, "must be finite")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise ConfigError(param, f"must be {'>' if lo_open else '>='} {lo}, got {value}")
    if hi is not None and (value > hi or (hi_open and value == hi)):
        raise ConfigError(param, f"must be {'<' if hi_open else '<='} {hi}, got {value}")
    return value


def check_bool(param: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(param, f"must be true or false, got {value!r}")
    return bool(value)


def check_choice(param: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ConfigError(param, f"must be one of {', '.join(choices)}, got {value!r}")
    return str(value)


def check_magnitude(x: np.ndarray, limit: float, kind: str = "") -> None:
    """Reject rows with an entry beyond ``limit`` in absolute value (code ``degenerate``).

    ``limit`` is the kind's :attr:`Estimator.max_abs`, chosen so that the products
    the kind accumulates stay finite: the static kinds sum ``x x^T`` only
    (``1e150``: squares stay below ``1e300``); the coloured-noise kinds also
    multiply the covariance blocks together in Steps 1 and 2 (``1e100``); the
    recursive kinds square residuals scaled by their gains (lower still). Rows
    beyond it would overflow the state to Inf or NaN and poison it for good.
    """
    if not x.size:
        return
    hi, lo = float(x.max()), float(x.min())      # no |x| copy of a large batch
    if hi > limit or lo < -limit:
        top = max(hi, -lo)
        who = f"{kind} " if kind else ""
        raise RowsError(f"|x| = {top:g} exceeds {limit:g}, the largest magnitude {who}rows "
                        f"may hold (its accumulated products would overflow)",
                        code="degenerate")
