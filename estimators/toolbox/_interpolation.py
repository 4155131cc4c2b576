"""Offline errors-in-variables interpolation for a known model and noise.

Guidorzi, Diversi and Soverini, "Some issues on errors-in-variables
identification", Part III, "EIV Interpolation", eq. 18-26 (after Guidorzi,
Diversi and Soverini 2002, 2003): ``G`` (eq. 21-22), the constrained ML
estimate of a batch (Problem 1, eq. 24) and its error variances (eq. 26). The
recursive filter of eq. 27-35 (kind ``eiv-filter``) is in ``_eiv_filter``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# scipy is imported inside the functions that use it: importing it costs
# ~75 MB of RSS, which a daemon whose sessions never call them need not pay.


def _g_band(alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """The repeated row block [alpha_1 beta_1 ... alpha_n beta_n -1 beta_{n+1}] (eq. 21, 32)."""
    m = np.empty(2 * (alpha.size + 1))
    m[0:-2:2] = alpha
    m[1:-2:2] = beta[:-1]
    m[-2] = -1.0
    m[-1] = beta[-1]
    return m


def g_matrix(alpha: Any, beta: Any, length: int) -> np.ndarray:
    """``G`` of eq. 21 for ``length`` samples ordered ``[y(1) u(1) | y(2) u(2) | ...]`` (eq. 22)."""
    alpha = np.asarray(alpha, dtype=float)
    beta = np.asarray(beta, dtype=float)
    n = alpha.size
    m = _g_band(alpha, beta)
    g = np.zeros((length - n, 2 * length))
    for i in range(length - n):
        g[i, 2 * i: 2 * i + m.size] = m
    return g


def interpolate(rows: Any, alpha: Any, beta: Any, sigma_u: float, sigma_y: float,
                sigma_yu: float, *, variances: bool = True) -> dict[str, np.ndarray]:
    """Optimal EIV interpolation of a batch (Part III eq. 24) and its error variances (eq. 26).

    ``rows`` is ``(L, 2)`` with columns ``[u, y]`` (the ``eiv-filter`` row layout).
    Returns ``u_hat``, ``y_hat`` (the ML estimates of the noise-free samples under
    ``G v^ = 0``) and, with ``variances``, ``var_u``, ``var_y``: the diagonal of
    the error covariance of eq. 26 for every sample. ``G S G^T`` is banded
    (bandwidth ``n``) and factored as such; the variances cost ``O(L^2 n)``
    time and ``O(L n)`` memory per chunk of columns.
    """
    from scipy.linalg import cho_solve_banded, cholesky_banded
    rows = np.asarray(rows, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    beta = np.asarray(beta, dtype=float)
    n = alpha.size
    length = rows.shape[0]
    if rows.ndim != 2 or rows.shape[1] != 2 or length <= n:
        raise ValueError(f"rows must be (L, 2) with L > n = {n}")
    s2 = np.array([[sigma_y, sigma_yu], [sigma_yu, sigma_u]])
    v = np.column_stack([rows[:, 1], rows[:, 0]]).reshape(-1)       # [y1 u1 y2 u2 ...]
    m = _g_band(alpha, beta)
    k = length - n
    # G S G^T is Toeplitz-banded: c_j = m_{(shifted by j steps)} S m^T
    blocks = m.reshape(n + 1, 2)
    c = np.zeros(n + 1)
    for j in range(n + 1):
        c[j] = float(np.sum((blocks[j:] @ s2) * blocks[: n + 1 - j]))
    ab = np.zeros((n + 1, k))                                       # upper banded storage
    for j in range(n + 1):
        ab[n - j, j:] = c[j]
    chol = cholesky_banded(ab)

    def g_apply(vec: np.ndarray) -> np.ndarray:                     # G @ vec, vec (2L, ...)
        out = np.zeros((k, *vec.shape[1:]))
        for j in range(m.size):
            out += m[j] * vec[j: j + 2 * k: 2]
        return out

    def gt_apply(w: np.ndarray) -> np.ndarray:                      # G^T @ w, w (k, ...)
        out = np.zeros((2 * length, *w.shape[1:]))
        for j in range(m.size):
            out[j: j + 2 * k: 2] += m[j] * w
        return out

    def s_apply(vec: np.ndarray) -> np.ndarray:                     # block-diagonal S
        pairs = vec.reshape(length, 2, *vec.shape[1:])
        return np.einsum("ab,lb...->la...", s2, pairs).reshape(vec.shape)

    lam = cho_solve_banded((chol, False), g_apply(v))
    v_hat = v - s_apply(gt_apply(lam))
    out = {"u_hat": v_hat[1::2].copy(), "y_hat": v_hat[0::2].copy()}
    if variances:
        diag = np.empty(2 * length)
        sdiag = np.tile([sigma_y, sigma_u], length)
        chunk = 256
        for start in range(0, 2 * length, chunk):
            stop = min(start + chunk, 2 * length)
            e = np.zeros((2 * length, stop - start))
            e[np.arange(start, stop), np.arange(stop - start)] = 1.0
            b = g_apply(s_apply(e))                                 # columns of G S
            diag[start:stop] = sdiag[start:stop] - np.sum(
                b * cho_solve_banded((chol, False), b), axis=0)
        out["var_u"] = diag[1::2].copy()
        out["var_y"] = diag[0::2].copy()
    return out


def steady_interpolation_variances(alpha: Any, beta: Any, sigma_u: float, sigma_y: float,
                                   sigma_yu: float) -> tuple[float, float]:
    """Eq. 26 error variances far from both ends of a long batch (the interior value)."""
    n = len(alpha)
    length = 60 * (n + 1) + 41
    out = interpolate(np.zeros((length, 2)), alpha, beta, sigma_u, sigma_y, sigma_yu)
    mid = length // 2
    return float(out["var_u"][mid]), float(out["var_y"][mid])
