"""Window layout and exactly reproducible moment accumulation for the dynamic kinds.

Linden, Vinsonneau and Burnham, "Gradient-based approaches for recursive
Frisch scheme identification" (the RFS paper), eq. 14, 20 and 24-26; Guidorzi,
Diversi and Soverini, Part II, eq. 3-5 (Hankel covariances).

Every covariance the dynamic Frisch scheme needs (``Sigma_phibar`` of eq. 12/14,
``Sigma_zeta_phibar`` of eq. 20, the lagged residual covariances of the
covariance-matching criterion, the one-lag-larger matrix of the shifted-relation
criterion) is a sub-block of the covariance of one *window* vector::

    w_t = [y_t .. y_{t-L},  u1_t .. u1_{t-L},  ...,  um_t .. um_{t-L}]

so a session accumulates a single matrix ``Sigma_w``. With forgetting factor
``lambda`` (eq. 24) the recursion (25)-(26),

    Sigma^k = Sigma^{k-1} + gamma_k (w_k w_k^T - Sigma^{k-1}),
    gamma_k = gamma_{k-1} / (lambda + gamma_{k-1}),  gamma_1 = 1,

has the closed form ``Sigma^k = S_k / W_k`` with ``S_k = lambda S_{k-1} + w_k w_k^T``
and ``W_k = lambda W_{k-1} + 1 = 1/gamma_k``. :class:`WindowMoments` evaluates
that closed form in blocks of ``BLOCK`` windows aligned on absolute window
indices (plus a vectorised pass over the pending windows), so the result is a
deterministic function of the sample stream, bit for bit independent of how the
stream was split into batches, while each batch is processed with numpy.
"""

from __future__ import annotations

from typing import Any

import numpy as np

BLOCK = 256


class Layout:
    """Index arithmetic for the window vector of a MISO ARX-EIV model.

    Rows are ``[u1 .. um, y]``. ``phibar`` is eq. 6d generalised to ``m``
    inputs: ``[-y_t, -y_{t-1} .. -y_{t-na}, u1_{t-1} .. u1_{t-nb}, ..., um_{t-nb}]``;
    ``zeta`` is eq. 21 for every input: ``[ui_{t-nb-n_zeta} .. ui_{t-nb-1}]``.
    """

    def __init__(self, na: int, nb: int, m: int, lags: int) -> None:
        self.na, self.nb, self.m, self.L = na, nb, m, lags
        self.width_row = m + 1
        self.d = (m + 1) * (lags + 1)

    def y(self, lag: int) -> int:
        return lag

    def u(self, i: int, lag: int) -> int:
        return (i + 1) * (self.L + 1) + lag

    def phibar(self, shift: int = 0, extra: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Indices and signs of ``phibar_{t-shift}``, with ``extra`` more lags per signal.

        ``extra = 1`` gives the regressor of the one-lag-larger covariance used
        by the shifted-relation criterion (Part II, eq. 13-17).
        """
        idx = [self.y(shift + j) for j in range(self.na + 1 + extra)]
        sign = [-1.0] * (self.na + 1 + extra)
        for i in range(self.m):
            idx += [self.u(i, shift + j) for j in range(1, self.nb + 1 + extra)]
            sign += [1.0] * (self.nb + extra)
        return np.array(idx, dtype=np.intp), np.array(sign)

    def zeta(self, n_zeta: int) -> np.ndarray:
        idx: list[int] = []
        for i in range(self.m):
            idx += [self.u(i, self.nb + n_zeta - j) for j in range(n_zeta)]
        return np.array(idx, dtype=np.intp)

    def windows(self, raw: np.ndarray) -> np.ndarray:
        """Window vectors of every row of ``raw`` that has ``L`` predecessors in it.

        ``raw`` is ``(r, m+1)`` in row layout; the result is ``(max(r-L, 0), d)``.
        """
        r = raw.shape[0]
        count = r - self.L
        if count <= 0:
            return np.zeros((0, self.d))
        out = np.empty((count, self.d))
        cols = [self.m] + list(range(self.m))  # y first, then u1..um
        for block, c in enumerate(cols):
            view = np.lib.stride_tricks.sliding_window_view(raw[:, c], self.L + 1)
            out[:, block * (self.L + 1):(block + 1) * (self.L + 1)] = view[:, ::-1]
        return out


def fold(mean: np.ndarray, weight: float, wins: np.ndarray, lam: float
         ) -> tuple[np.ndarray, float]:
    """Closed form of eq. 25-26 over the windows ``wins`` (oldest first)."""
    p = wins.shape[0]
    if lam == 1.0:
        w = np.ones(p)
        decay = 1.0
    else:
        w = lam ** np.arange(p - 1, -1, -1, dtype=np.float64)
        decay = lam ** p
    base = decay * weight
    new_weight = base + float(w.sum())
    s = (wins * w[:, None]).T @ wins
    return (base * mean + s) / new_weight, new_weight


class WindowMoments:
    """``Sigma_w`` of eq. 25-26, reproducible bit for bit under any batch split."""

    def __init__(self, layout: Layout, lam: float) -> None:
        self.layout = layout
        self.lam = lam
        d = layout.d
        self.mean = np.zeros((d, d))
        self.weight = 0.0
        self.done = 0                      # windows folded in complete blocks
        self.tail = np.zeros((0, layout.width_row))  # rows from the first pending window

    def update(self, rows: np.ndarray) -> None:
        tail = np.concatenate([self.tail, rows]) if self.tail.size else np.array(rows)
        L = self.layout.L
        mean, weight, done = self.mean, self.weight, self.done
        while tail.shape[0] - L >= BLOCK:
            wins = self.layout.windows(tail[:BLOCK + L])
            mean, weight = fold(mean, weight, wins, self.lam)
            done += BLOCK
            tail = tail[BLOCK:]
        self.mean, self.weight, self.done, self.tail = mean, weight, done, np.array(tail)

    @property
    def count(self) -> int:
        return self.done + max(self.tail.shape[0] - self.layout.L, 0)

    def current(self) -> tuple[np.ndarray, float] | None:
        """``(Sigma_w, W)`` over every window so far, or None before the first window."""
        if self.count == 0:
            return None
        wins = self.layout.windows(self.tail)
        if wins.shape[0] == 0:
            return self.mean.copy(), self.weight
        return fold(self.mean, self.weight, wins, self.lam)

    def get_state(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "weight": float(self.weight), "done": int(self.done),
                "tail": self.tail.copy()}

    def set_state(self, data: dict[str, Any]) -> None:
        self.mean = np.array(data["mean"], dtype=np.float64)
        self.weight = float(data["weight"])
        self.done = int(data["done"])
        self.tail = np.array(data["tail"], dtype=np.float64).reshape(-1, self.layout.width_row)
