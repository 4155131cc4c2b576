"""Streaming sample covariance of lagged regressors, summed in a fixed order.

Helper for the Frisch-toolbox kinds (``noisy-ar``, ``blind-fir``,
``frisch-pair``). The covariance matrices of Part III of Guidorzi, Diversi and
Soverini, "Some issues on errors-in-variables identification" (eq. 8 for the
blind FIR problem, eq. 14-17 for the noisy AR problem) are sums of outer
products of regressor vectors built from the last ``lags + 1`` samples of each
channel.

The sums here are accumulated *sequentially*, one regressor after the other
(``numpy.add.accumulate`` along the time axis), so that feeding a stream row by
row, in one batch or in any split produces bit-for-bit the same matrix. The
estimates computed from it (which involve searches and root finding) are then
exactly independent of how the stream was chunked.
"""

from __future__ import annotations

import numpy as np

_CHUNK = 2048


def lagged_regressors(tail: np.ndarray, x: np.ndarray, lags: int) -> tuple[np.ndarray, np.ndarray]:
    """Regressors ``phi(t)`` that become complete with the new rows ``x``.

    ``tail`` holds the last (at most ``lags``) rows seen before ``x``. For every
    time ``t`` with ``lags`` predecessors, ``phi(t)`` stacks, channel after
    channel, the samples ``z(t - lags), ..., z(t)`` (oldest first, as the
    Hankel rows of eq. 7 of Part III). Returns ``(phi, new_tail)`` with ``phi``
    of shape ``(m, channels * (lags + 1))``.
    """
    z = np.vstack([tail, x]) if tail.shape[0] else x
    c = z.shape[1]
    new_tail = z[max(z.shape[0] - lags, 0):].copy() if lags else np.zeros((0, c))
    m = z.shape[0] - lags
    if m <= 0:
        return np.zeros((0, c * (lags + 1))), new_tail
    idx = np.arange(m)[:, None] + np.arange(lags + 1)[None, :]      # (m, lags+1)
    phi = z[idx]                                                     # (m, lags+1, c)
    phi = np.ascontiguousarray(np.transpose(phi, (0, 2, 1))).reshape(m, c * (lags + 1))
    return phi, new_tail


def accumulate_outer(total: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``total + sum_t phi_t phi_t^T`` summed strictly in time order (a new array)."""
    out = total.copy()
    for start in range(0, phi.shape[0], _CHUNK):
        p = phi[start:start + _CHUNK]
        outer = p[:, :, None] * p[:, None, :]
        out = np.add.accumulate(np.concatenate([out[None], outer]), axis=0)[-1]
    return out


def accumulate_sum(total: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``total + sum_t rows_t`` summed strictly in time order (a new array)."""
    if rows.shape[0] == 0:
        return total.copy()
    return np.add.accumulate(np.concatenate([total[None], rows]), axis=0)[-1]
