"""Small-matrix linear algebra of the coloured-output-noise Frisch scheme.

Closed forms for the 1x1 .. 3x3 blocks that ``_step1`` and
``_step2`` handle once per sample: ``A^-1 b``, ``A^-1``, the
extreme eigenvalues of the symmetric part, positive definiteness, the Cholesky
factor and a condition-number test. No paper equation of their own; they serve
the ``lambda_min`` of ``B_k`` (eq. 21, 41, 47), ``theta`` of eq. (34) and the
feasible set of eq. (63) of Linden & Burnham (2008).
"""

from __future__ import annotations

import math

import numpy as np

# ----------------------------------------------------- small-matrix helpers
# The recursive kind works on 1x1 .. 3x3 blocks once per sample, where numpy's
# LAPACK wrappers cost ~10 us a call; closed forms for n <= 2 keep the per-sample
# work small. Results equal the LAPACK ones to rounding.


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A^-1 b`` for a small square ``A`` (raises ``LinAlgError`` if singular)."""
    n = A.shape[0]
    if n == 1:
        if A[0, 0] == 0.0:
            raise np.linalg.LinAlgError("singular")
        return b / A[0, 0]
    if n == 2:
        (a, c), (d, e) = A.tolist()
        det = a * e - c * d
        if det == 0.0:
            raise np.linalg.LinAlgError("singular")
        if b.ndim == 1:
            b0, b1 = b.tolist()
            return np.array([(e * b0 - c * b1) / det, (a * b1 - d * b0) / det])
        return (np.array([[e, -c], [-d, a]]) / det) @ b
    return np.linalg.solve(A, b)


def _inv(A: np.ndarray) -> np.ndarray:
    """``A^-1`` for a small square ``A`` (raises ``LinAlgError`` if singular)."""
    if A.shape[0] == 2:
        (a, c), (d, e) = A.tolist()
        det = a * e - c * d
        if det == 0.0:
            raise np.linalg.LinAlgError("singular")
        return np.array([[e / det, -c / det], [-d / det, a / det]])
    return _solve(A, np.eye(A.shape[0]))


def _lmin(A: np.ndarray) -> float:
    """Smallest eigenvalue of the symmetric part of a small ``A``."""
    n = A.shape[0]
    if n == 1:
        return float(A[0, 0])
    if n == 2:
        (a, b), (c, d) = A.tolist()
        return 0.5 * (a + d) - math.hypot(0.5 * (a - d), 0.5 * (b + c))
    return float(np.linalg.eigvalsh(0.5 * (A + A.T))[0])


def _lmax(A: np.ndarray) -> float:
    return -_lmin(-A)


def _is_pd(M: np.ndarray) -> bool:
    """Positive definiteness of a small symmetric ``M`` (Sylvester / Cholesky)."""
    n = M.shape[0]
    if n == 1:
        return bool(M[0, 0] > 0.0)
    if n == 2:
        (a, b), (c, d) = M.tolist()
        return a > 0.0 and a * d - b * c > 0.0
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return False
    return True


def _chol(M: np.ndarray) -> np.ndarray | None:
    """Lower Cholesky factor of a small symmetric ``M``, ``None`` if not PD."""
    n = M.shape[0]
    if n == 1:
        return np.sqrt(M) if M[0, 0] > 0.0 else None
    if n == 2:
        if not _is_pd(M):
            return None
        l11 = math.sqrt(M[0, 0])
        l21 = M[1, 0] / l11
        return np.array([[l11, 0.0], [l21, math.sqrt(max(M[1, 1] - l21 * l21, 0.0))]])
    try:
        return np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return None


def well_conditioned(A: np.ndarray, limit: float) -> bool:
    """``cond(A) <= limit`` without dividing by a zero singular value."""
    if not np.all(np.isfinite(A)):
        return False
    sv = np.linalg.svd(A, compute_uv=False)
    return bool(sv[-1] > 0.0 and sv[0] <= limit * sv[-1])
