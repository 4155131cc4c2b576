"""Covariance bookkeeping of the coloured-output-noise Frisch scheme (eq. 44-45).

The index sets of the stacked regressor ``z`` (:class:`Layout`, with the Toeplitz
map of eq. 18 and ``J_bar`` of eq. 31), the weighted sums of eq. (44)
(:func:`accumulate`) and the normalised blocks of eq. (17)-(30) that the two
steps use (:class:`Blocks`, :func:`blocks`). Reference: Linden & Burnham (2008),
see :mod:`frisch.estimators.coloured`.

Notation (paper §2): rows are ``[u_i, y_i]``;
``phi_i = [-y_{i-1} .. -y_{i-na}, u_{i-1} .. u_{i-nb}]`` (eq. 10),
``theta = [a_1 .. a_na, b_1 .. b_nb]`` (eq. 8a) with
``A(q^-1) = 1 + a_1 q^-1 + ...``, instruments ``zeta_i = [u_{i-nb-1} .. u_{i-nb-l}]``
(eq. 24) and ``delta_bar_i = [u_{i-1} .. u_{i-nb-l}]`` (eq. 30).

All sample moments are blocks of one covariance of the stacked vector

    z_i = [-y_i, -y_{i-1}, ..., -y_{i-na}, u_{i-1}, ..., u_{i-nb-l}]

(length ``na + 1 + nb + l``), kept as an exponentially weighted sum
``S_k = lambda S_{k-1} + z_k z_k^T`` with weight ``W_k = lambda W_{k-1} + 1``, so
``S_k / W_k`` is eq. (44) with ``gamma_k = 1 / W_k`` (eq. 45 with ``gamma_1 = 1``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

MAX_ABS = 1e100  # rows beyond this would overflow the second moments


# ----------------------------------------------------------------- layout
@dataclasses.dataclass(frozen=True)
class Layout:
    """Index sets of the blocks of ``z`` (see module docstring)."""

    na: int
    nb: int
    l: int  # noqa: E741 - the paper's name

    def __post_init__(self) -> None:
        na, nb, l = self.na, self.nb, self.l  # noqa: E741
        n = na + 1 + nb + l
        put = object.__setattr__
        put(self, "n", n)
        put(self, "history", max(na, nb + l))     # past rows before the first full z
        put(self, "n_theta", na + nb)
        put(self, "ybar", np.arange(0, na + 1))    # phi_bar_y = [-y_i .. -y_{i-na}]
        put(self, "phi_y", np.arange(1, na + 1))
        put(self, "phi_u", np.arange(na + 1, na + 1 + nb))
        put(self, "dbar", np.arange(na + 1, n))    # delta_bar: input lags 1 .. nb + l
        put(self, "phi", np.concatenate([self.phi_y, self.phi_u]))
        put(self, "phibar", np.concatenate([self.ybar, self.phi_u]))
        put(self, "ix_dphi", np.ix_(self.dbar, self.phi))
        put(self, "ix_pbar", np.ix_(self.phibar, self.phibar))
        put(self, "ix_dd", np.ix_(self.dbar, self.dbar))
        k = na + 1
        put(self, "toe", np.abs(np.arange(k)[:, None] - np.arange(k)[None, :]))
        H_idx = np.zeros((na, k, k))  # H[j-1, tau] = sum_m abar_m [|j - m| == tau]
        for j in range(1, na + 1):
            for m in range(k):
                H_idx[j - 1, abs(j - m), m] = 1.0
        put(self, "H_idx", H_idx)

    n: int = dataclasses.field(init=False, repr=False, compare=False)
    history: int = dataclasses.field(init=False, repr=False, compare=False)
    n_theta: int = dataclasses.field(init=False, repr=False, compare=False)
    ybar: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    phi_y: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    phi_u: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    dbar: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    phi: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    phibar: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    ix_dphi: tuple = dataclasses.field(init=False, repr=False, compare=False)
    ix_pbar: tuple = dataclasses.field(init=False, repr=False, compare=False)
    ix_dd: tuple = dataclasses.field(init=False, repr=False, compare=False)
    toe: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    H_idx: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)

    def toeplitz(self, rho: np.ndarray) -> np.ndarray:
        """Symmetric Toeplitz matrix of ``rho`` (eq. 18, size ``na + 1``)."""
        return rho[self.toe]

    def jbar(self) -> np.ndarray:
        """``J_bar`` of eq. (31): ``(nb + l) x (na + nb)``, ``I_nb`` in the top right."""
        out = np.zeros((self.nb + self.l, self.n_theta))
        out[np.arange(self.nb), self.na + np.arange(self.nb)] = 1.0
        return out

    def regressors(self, hist: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Stack ``z_i`` for every new row of ``x`` that has a full history.

        ``hist`` holds the last (at most ``history``) earlier rows ``[u, y]``.
        Returns an ``(m, n)`` array (``m`` may be 0).
        """
        data = np.vstack([hist, x]) if hist.shape[0] else x
        first = self.history  # hist never holds more than ``history`` rows
        if data.shape[0] <= first:
            return np.zeros((0, self.n))
        m = data.shape[0] - first
        t = first + np.arange(m)
        z = np.empty((m, self.n))
        u, y = data[:, 0], data[:, 1]
        for j in range(self.na + 1):
            z[:, j] = -y[t - j]
        for j in range(self.nb + self.l):
            z[:, self.na + 1 + j] = u[t - 1 - j]
        return z


def accumulate(S: np.ndarray, W: float, W2: float, z: np.ndarray,
               lam: float) -> tuple[np.ndarray, float, float]:
    """Add regressors ``z`` (``m x n``) to the weighted sums (eq. 44 unnormalised).

    Returns new ``(S, W, W2)`` with ``S = sum lam^{k-i} z_i z_i^T``,
    ``W = sum lam^{k-i}`` and ``W2 = sum lam^{2(k-i)}``. Inputs are not modified.
    """
    m = z.shape[0]
    if m == 0:
        return S.copy(), W, W2
    if lam == 1.0:
        return S + z.T @ z, W + m, W2 + m
    w = lam ** np.arange(m - 1, -1, -1, dtype=np.float64)
    decay = lam**m
    return (decay * S + (z * w[:, None]).T @ z, decay * W + float(w.sum()),
            decay * decay * W2 + float((w * w).sum()))


# ----------------------------------------------------------------- blocks
@dataclasses.dataclass
class Blocks:
    """Normalised sample moments needed by the two steps (paper eq. 17-30)."""

    lay: Layout
    C: np.ndarray          # Sigma_z = S / W
    Sdp: np.ndarray        # Sigma_{delta_bar phi}     (nb+l) x (na+nb)   eq. (29)
    xi: np.ndarray         # xi_{delta_bar y}          (nb+l)             eq. (29)
    Sphibar: np.ndarray    # Sigma_{phi_bar}           (na+1+nb)^2        eq. (17a)
    Sybar: np.ndarray      # Sigma_{phi_bar_y}         (na+1)^2
    Syu: np.ndarray        # Sigma_{phi_bar_y phi_u}   (na+1) x nb
    Su: np.ndarray         # Sigma_{phi_u}             nb^2

    @property
    def Sdd(self) -> np.ndarray:  # Sigma_{delta_bar}, (nb+l)^2 (standard errors)
        return self.C[self.lay.ix_dd]


def blocks(S: np.ndarray, W: float, lay: Layout) -> Blocks:
    """Normalise the weighted sums and cut out the blocks (eq. 44 and 7)."""
    C = S / W
    Sp = C[lay.ix_pbar]
    k = lay.na + 1
    return Blocks(lay=lay, C=C, Sdp=C[lay.ix_dphi], xi=-C[lay.dbar, 0], Sphibar=Sp,
                  Sybar=Sp[:k, :k], Syu=Sp[:k, k:], Su=Sp[k:, k:])
