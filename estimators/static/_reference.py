"""The BBRF paper's literal formulation of the Frisch solution set, for tests and benchmarks.

``_frisch_set`` and ``_single_set`` compute the same quantities from one
factorisation; these functions follow the paper's equations one by one and
are only used to check it and to time it against (``frisch bench``).

[BBRF] Massaroli et al., "A Novel Recursive Linear Estimator Based on the
       Frisch Scheme" (``papers/bbrf-bounding-box-recursive-frisch.txt``).
"""

from __future__ import annotations

import math

import numpy as np

from ._frisch_set import free_indices


def reference_vertices(cov: np.ndarray, normalize: int) -> tuple[np.ndarray, np.ndarray]:
    """The paper's literal formulation, for verification and benchmarks only.

    For each j: ``sigma_j^2 = det Sigma / det Sigma_j`` [BBRF eq. 6] and the
    vertex spans the null space of ``Sigma - sigma_j^2 e_j e_j^T`` [BBRF eq. 10],
    taken as the right singular vector of the smallest singular value.
    Returns ``(vertices (n, n-1), max_noise (n,))``.
    """
    cov = np.asarray(cov, dtype=np.float64)
    n = cov.shape[0]
    free = free_indices(n, normalize)
    det = np.linalg.det(cov)
    vertices = np.empty((n, n - 1))
    noise = np.empty(n)
    for j in range(n):
        keep = free_indices(n, j)
        noise[j] = det / np.linalg.det(cov[np.ix_(keep, keep)])
        modified = cov.copy()
        modified[j, j] -= noise[j]
        a = np.linalg.svd(modified)[2][-1]
        vertices[j] = a[free] / a[normalize]
    return vertices, noise


def simplex_volume_eq8(vertices: np.ndarray) -> float:
    """Simplex volume from its vertices by the determinant of eq. 8 [BBRF]."""
    v = np.asarray(vertices, dtype=np.float64)      # (n, n-1): one vertex per row
    n = v.shape[0]
    mat = np.vstack([v.T, np.ones(n)])
    return abs(float(np.linalg.det(mat))) / math.factorial(n - 1)
