"""Exponentially weighted first and second moments of a row stream [RFS eq. 24-26].

[RFS] Linden et al., gradient-based recursive Frisch scheme
      (``papers/rfs-gradient-recursive-frisch.txt``), eq. 24-26 (forgetting).
"""

from __future__ import annotations

import numpy as np

#: OpenBLAS runs a GEMM on several threads above about 2.6e5 multiply-adds;
#: its workers then spin and, on a loaded machine, slow every later call by
#: 10-30x. Batch Gram matrices are therefore stacked products of row chunks
#: below that size, which stay on the calling thread.
_GEMM_SINGLE = 200_000


def _gram(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a.T @ b`` for tall (r, n) arrays as a stack of small single-threaded GEMMs."""
    r, n = a.shape
    chunk = max(8, _GEMM_SINGLE // (n * n))
    if r <= chunk:
        return a.T @ b
    full = (r // chunk) * chunk
    head = np.matmul(np.swapaxes(a[:full].reshape(-1, chunk, n), 1, 2),
                     b[:full].reshape(-1, chunk, n)).sum(axis=0)
    return head if full == r else head + a[full:].T @ b[full:]


def _moments_update(weight: float, mean: np.ndarray, scatter: np.ndarray, x: np.ndarray,
                    lam: float, demean: bool) -> tuple[float, np.ndarray, np.ndarray]:
    """Exponentially weighted moments after a batch ``x`` [RFS eq. 24-26].

    Row i of the stream has weight ``beta_i = lam^(k-i)`` at time k [RFS eq. 24];
    the normalised-gain recursion [RFS eq. 25-26]
    ``Sigma_k = Sigma_{k-1} + gamma_k (x_k x_k^T - Sigma_{k-1})``,
    ``gamma_k = gamma_{k-1} / (lam + gamma_{k-1})`` (``gamma_1 = 1``) is the
    weighted mean ``Sigma_k = sum beta_i x_i x_i^T / sum beta_i`` with
    ``gamma_k = 1 / sum beta_i``, which is what is stored: ``weight = sum beta``,
    ``scatter = sum beta x x^T`` (about zero) or, with ``demean``, the weighted
    scatter about the weighted mean, merged batch-wise (Chan et al.) so that
    a large offset does not cancel catastrophically. Without ``demean`` the
    mean is not needed and stays as given.
    """
    r = x.shape[0]
    if lam == 1.0:
        w = None
        decay = 1.0
        wb = float(r)
        xw = x
    else:
        w = lam ** np.arange(r - 1, -1, -1, dtype=np.float64)
        decay = lam**r
        wb = float(w.sum())
        xw = x * w[:, None]
    old_w = decay * weight
    new_w = old_w + wb
    if not demean:                           # the mean is not needed (kept at 0)
        # 1.0 * s == s exactly: without forgetting the product is skipped, same bits
        return new_w, mean, (scatter if decay == 1.0 else decay * scatter) + _gram(xw, x)
    mean_b = xw.sum(axis=0) / wb
    xc = x - mean_b
    scat_b = _gram(xc if w is None else xc * w[:, None], xc)
    delta = mean_b - mean
    new_scatter = decay * scatter + scat_b + (old_w * wb / new_w) * np.outer(delta, delta)
    new_mean = mean + (wb / new_w) * (mean_b - mean)
    return new_w, new_mean, new_scatter
