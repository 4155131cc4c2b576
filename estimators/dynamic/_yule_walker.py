"""Offline Yule-Walker references for the recursive Frisch scheme (RFS paper eq. 44-47).

``yw_gradient`` is the exact ``dJ/dsigma_u`` of the Yule-Walker criterion along
``S(Sigma)`` (RFS paper eq. 44-47), the offline counterpart of what
``_rfs`` tracks recursively; ``yw_path`` is the offline
Yule-Walker Frisch scheme (RAFS) at every sample count, vectorised: a second,
independent implementation of RFS eq. 14, 16a, 17, 19, 20, 23 and 50a, used by
the tests and ``scripts/rfs_paper_example.py`` (paper section 5). Both are
public names of :mod:`frisch.estimators.dynamic`.
"""

from __future__ import annotations

import math

import numpy as np


def yw_gradient(sbar: np.ndarray, szp: np.ndarray, theta: np.ndarray, sigma_y: float,
                sigma_u: float, na: int, nb: int) -> float:
    """``dJ/dsigma_u`` of the Yule-Walker criterion along ``S(Sigma)`` (RFS eq. 44-47).

    Exact form with a linear solve (the offline counterpart of what
    ``_rfs`` tracks recursively). eq. 47c is taken with
    ``abar = [1 a^T]^T``: ``d sigma_y/d sigma_u = -b^T b / (1 + a^T a)``.
    """
    a, b = theta[:na], theta[na:]
    tb = np.r_[1.0, theta]
    g = 2.0 * szp[:, 1:].T @ (szp @ tb)                                    # eq. 46
    dsy = -float(b @ b) / (1.0 + float(a @ a))                             # eq. 47c
    d = np.r_[np.full(na, sigma_y), np.full(nb, sigma_u)]
    c = np.r_[dsy * a, b]                                                   # eq. 47a-b
    return float(c @ np.linalg.solve(sbar[1:, 1:] - np.diag(d), g))        # eq. 44


def yw_path(regs: np.ndarray, na: int, nb: int, start: int, grid: int = 13, iters: int = 34
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The offline Yule-Walker Frisch scheme (RAFS) at every k, vectorised over k.

    ``regs`` are the stacked regressors ``[phibar_k, zeta_k]`` (lambda = 1). A
    second, independent implementation of RFS eq. 14, 16a, 17, 19, 20, 23 and
    50a: cumulative covariances, then a grid and a golden-section search on
    ``sigma_u`` for all k at once (the covariances before ``start`` are frozen at
    ``start``). Returns ``sigma_u^k``, ``sigma_y^k`` and ``Sigma_phibar^k``. Used by
    the tests and ``scripts/rfs_paper_example.py`` to feed the exact ``sigma_u``
    to the RFS (paper section 5).
    """
    n, ny = na + nb + 1, na + 1
    k = np.arange(1, len(regs) + 1)[:, None, None]
    c = np.cumsum(regs[:, :, None] * regs[:, None, :n], axis=0) / k
    c[:start] = c[start]
    s, z = c[:, :n], c[:, n:]
    sy, syu, su = s[:, :ny, :ny], s[:, :ny, ny:], s[:, ny:, ny:]
    suy = np.swapaxes(syu, 1, 2)
    smax = np.linalg.eigvalsh(su - suy @ np.linalg.solve(sy, syu))[:, 0]     # eq. 50a
    eye = np.eye(nb)

    def point(sig_u):
        zm = np.linalg.solve(su - sig_u[:, None, None] * eye, suy)
        a_mat = sy - syu @ zm                                                  # eq. 17
        lam, vec = np.linalg.eigh(0.5 * (a_mat + np.swapaxes(a_mat, 1, 2)))
        abar = vec[:, :, 0] / vec[:, :1, 0]
        tb = np.concatenate([abar, -np.einsum("kpi,ki->kp", zm, abar)], axis=1)
        e = np.einsum("kqi,ki->kq", z, tb)
        return (e * e).sum(1), lam[:, 0]                                       # eq. 19, 16a

    rhos = np.linspace(0.0, 1.0, grid)
    best = np.argmin(np.stack([point(r * smax)[0] for r in rhos], axis=1), axis=1)
    lo, hi = rhos[np.maximum(best - 1, 0)], rhos[np.minimum(best + 1, grid - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(iters):
        c1, c2 = hi - g * (hi - lo), lo + g * (hi - lo)
        left = point(c1 * smax)[0] < point(c2 * smax)[0]
        hi, lo = np.where(left, c2, hi), np.where(left, lo, c1)
    sig_u = 0.5 * (lo + hi) * smax
    return sig_u, point(sig_u)[1], s
