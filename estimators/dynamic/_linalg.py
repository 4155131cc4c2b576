"""Small linear-algebra helpers of the dynamic Frisch scheme (``_frisch``).

The LAPACK gufuncs behind ``numpy.linalg`` without the ~10 us wrapper of each
call (same results: the wrappers only check and dispatch), the symmetric part
of a stack of matrices and its smallest eigenvalue.
"""

from __future__ import annotations

import numpy as np

try:
    from numpy.linalg import _umath_linalg as _lapack

    def _eigh_raw(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _lapack.eigh_lo(a, signature="d->dd")

    def _eigvalsh_raw(a: np.ndarray) -> np.ndarray:
        return _lapack.eigvalsh_lo(a, signature="d->d")

    def _solve_raw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _lapack.solve(a, b, signature="dd->d")
except (ImportError, AttributeError):  # pragma: no cover - other numpy layouts
    _eigh_raw, _eigvalsh_raw, _solve_raw = np.linalg.eigh, np.linalg.eigvalsh, np.linalg.solve


class Singular(Exception):
    """The data covariance is singular (e.g. constant input): nothing is identifiable."""


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def _lmin(a: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(_sym(a))[0])
