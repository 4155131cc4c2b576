"""Window covariances of kind ``bbrf`` [BBRF eq. 9], block or sliding.

[BBRF] Massaroli et al., "A Novel Recursive Linear Estimator Based on the
       Frisch Scheme" (``papers/bbrf-bounding-box-recursive-frisch.txt``).

``win`` is the window state of a ``bbrf`` estimator (``buf``: rows not yet in a
complete window or the last ``m`` rows; ``s2``, ``s1``, ``shift``: the sliding
scatter); each function returns the covariances of the windows completed by
``x`` and the new window state.
"""

from __future__ import annotations

import numpy as np


def block_windows(win: dict[str, np.ndarray], x: np.ndarray, m: int, demean: bool
                  ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Non-overlapping windows [BBRF eq. 9]: covariances and the rows left over."""
    n = x.shape[1]
    buf = np.concatenate([win["buf"], x]) if win["buf"].shape[0] else x
    k = buf.shape[0] // m
    keep = {**win, "buf": buf[k * m:].copy()}
    if k == 0:
        return np.zeros((0, n, n)), keep
    w = buf[: k * m].reshape(k, m, n)
    if demean:
        w = w - w.mean(axis=1, keepdims=True)
    return np.matmul(np.swapaxes(w, 1, 2), w) / m, keep


def sliding_windows(win: dict[str, np.ndarray], t0: int, x: np.ndarray, m: int, demean: bool
                    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """One window per row, by rank-one add/remove of the window scatter.

    ``S(t) = S(t-1) + y_t y_t^T - y_{t-m} y_{t-m}^T`` (``y = x - shift``),
    accumulated strictly in stream order (so any split of the stream gives
    bit-identical sums). Drift guard: whenever the global row index is a
    multiple of m the window scatter is recomputed exactly from its rows
    (and, with ``demean``, the shift reset to that window's mean so that
    large offsets do not cancel). Amortised cost O(n^2) per row. ``t0`` is
    the number of rows before ``x``.
    """
    n = x.shape[1]
    buf = np.concatenate([win["buf"], x]) if win["buf"].shape[0] else x
    off = t0 - win["buf"].shape[0]         # buf[i] is global row off + i + 1 (1-based)
    t_first, t_last = max(m, t0 + 1), t0 + x.shape[0]
    s2, s1, shift = win["s2"], win["s1"], win["shift"]
    s2_parts: list[np.ndarray] = []
    s1_parts: list[np.ndarray] = []
    t = t_first
    while t <= t_last:
        if t % m == 0:                     # anchor: exact recompute
            rows = buf[t - m - off: t - off]
            shift = rows.mean(axis=0) if demean else np.zeros(n)
            y = rows - shift
            s2 = y.T @ y
            s1 = y.sum(axis=0)
            s2_parts.append(s2[None])
            s1_parts.append(s1[None])
            t += 1
            continue
        t_end = min((t // m + 1) * m - 1, t_last)
        new = np.arange(t, t_end + 1) - off - 1
        yn = buf[new] - shift
        yo = buf[new - m] - shift
        d = yn[:, :, None] * yn[:, None, :] - yo[:, :, None] * yo[:, None, :]
        seq = np.cumsum(np.concatenate([s2[None], d]), axis=0)[1:]
        s2 = seq[-1]
        s2_parts.append(seq)
        if demean:
            seq1 = np.cumsum(np.concatenate([s1[None], yn - yo]), axis=0)[1:]
            s1 = seq1[-1]
            s1_parts.append(seq1)
        t = t_end + 1
    keep = {"buf": buf[-m:].copy(), "s2": np.array(s2, copy=True),
            "s1": np.array(s1, copy=True), "shift": np.array(shift, copy=True)}
    if not s2_parts:
        return np.zeros((0, n, n)), keep
    big = np.concatenate(s2_parts)
    if demean:
        big1 = np.concatenate(s1_parts)
        big = big - big1[:, :, None] * big1[:, None, :] / m
    return big / m, keep
