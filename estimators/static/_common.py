"""Config checks and estimate entries shared by the static kinds ``frisch`` and ``bbrf``.

[BBRF] Massaroli et al., "A Novel Recursive Linear Estimator Based on the
       Frisch Scheme" (``papers/bbrf-bounding-box-recursive-frisch.txt``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .._errors import ConfigError
from .._validate import check_int

#: Rows whose magnitude exceeds this would overflow x x^T sums (``check_magnitude``'s limit).
MAX_ABS = 1e150


def _check_normalize(value: Any, n: int) -> int:
    if value is None:
        return n - 1
    k = check_int("normalize", value, lo=-n, hi=n - 1)
    return k % n


def _check_noise_cov(value: Any, n: int) -> tuple | None:
    """Known noise covariance: an n x n symmetric PSD matrix or its diagonal."""
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError("noise_cov", "must be a list of numbers or an n x n matrix") from None
    if not np.isfinite(arr).all():
        raise ConfigError("noise_cov", "must be finite")
    if arr.shape == (n,):
        if (arr < 0).any():
            raise ConfigError("noise_cov", "variances must be >= 0")
        return tuple(float(v) for v in arr)
    if arr.shape == (n, n):
        scale = max(float(np.abs(arr).max()), 1e-300)
        if np.abs(arr - arr.T).max() > 1e-12 * scale:
            raise ConfigError("noise_cov", "matrix must be symmetric")
        if np.linalg.eigvalsh(arr).min() < -1e-12 * scale:
            raise ConfigError("noise_cov", "matrix must be positive semidefinite")
        return tuple(tuple(float(v) for v in row) for row in arr)
    raise ConfigError("noise_cov", f"must have length {n} or shape {n}x{n}, got {arr.shape}")


def _noise_matrix(noise_cov: tuple | None) -> np.ndarray | None:
    if noise_cov is None:
        return None
    arr = np.asarray(noise_cov, dtype=np.float64)
    return np.diag(arr) if arr.ndim == 1 else arr



def _field(default: Any, doc: str) -> Any:
    return dataclasses.field(default=default, metadata={"doc": doc})


def _describe(fs: Any, prefix: str = "") -> dict[str, Any]:
    """Estimate entries of one Frisch solution set (``fs`` from frisch_set)."""
    out: dict[str, Any] = {
        f"{prefix}maxcor_one": bool(fs.maxcor_one),
        f"{prefix}maxcor_margin": float(fs.maxcor_margin),
        f"{prefix}max_noise_variances": fs.max_noise.tolist(),
    }
    if fs.bounded:
        out[f"{prefix}vertices"] = fs.vertices.tolist()
        out[f"{prefix}simplex_volume"] = fs.simplex_volume
    else:
        out[f"{prefix}vertices"] = None
        out[f"{prefix}simplex_volume"] = None
    return out
