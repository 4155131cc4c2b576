"""Block-window updates of many ``bbrf`` estimators in stacked numpy calls [BBRF eq. 9-12].

[BBRF] Massaroli et al., "A Novel Recursive Linear Estimator Based on the
       Frisch Scheme" (``papers/bbrf-bounding-box-recursive-frisch.txt``).

One ``BBRF.update`` costs some twenty numpy calls whatever its size, so a
daemon that feeds hundreds of sessions a few rows each spends its time in
call overhead. :func:`update_many` takes the estimators of one block-window
config together: the windows their batches complete are stacked into one
``(K, m, n)`` array, and the window covariances ``X^T X / m`` [eq. 9], their
simplex boxes [Definition 3, eq. 6, 10] with Kalman's test, and the running
bounds ``gamma = max l``, ``mu = min u`` [eq. 11-12] (segment maxima and
minima, ``np.maximum.reduceat``) are one call each for all of them. Each
per-window operation is the one ``BBRF._update`` performs, on arrays of the
same strides, and maxima and minima are exact, so every state is bit for bit
what one ``update`` per estimator leaves (``check_update_many_equals_update``
in the conformance suite). The total moments [RFS eq. 24-26] stay one call
per estimator, as the expiry ring and the robust quantile sketch do.

Sliding windows, a config met once, and a batch too large for one stack go
through ``update`` itself.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from .._errors import RowsError
from .._validate import check_batch
from ._frisch_set import window_boxes
from ._moments import _moments_update
from ._p2_quantile import _p2_feed

__all__ = ["update_many"]

#: At most this many floats of window covariances in one stack (as ``BBRF._update``).
STACK_FLOATS = 2_000_000

Refused = Callable[[int, Exception], None]


class _Item(NamedTuple):
    """One estimator's checked batch, before anything is committed."""

    index: int
    est: Any
    rows: int                                      # rows of the batch
    tot: tuple[float, np.ndarray, np.ndarray]      # the total moments after it
    buf: np.ndarray                                # pending rows + the batch
    k: int                                         # windows it completes


def update_many(estimators: Sequence[Any], batches: Sequence[Any], refused: Refused
                ) -> list[bool]:
    """``BBRF.update_many``: see the module docstring and ``Estimator.update_many``."""
    taken = [False] * len(estimators)
    groups: dict[tuple, list[int]] = {}
    for i, est in enumerate(estimators):
        cfg = est.config
        if cfg.window != "block":
            _single(estimators, batches, i, refused, taken)
            continue
        key = (cfg.n, cfg.m, cfg.normalize, cfg.demean, cfg.reject_maxcor, cfg.noise_cov)
        groups.setdefault(key, []).append(i)
    for idx in groups.values():
        if len(idx) == 1:
            _single(estimators, batches, idx[0], refused, taken)
        else:
            _stacked(estimators, batches, idx, refused, taken)
    return taken


def _single(estimators: Sequence[Any], batches: Sequence[Any], i: int, refused: Refused,
            taken: list[bool]) -> None:
    try:
        estimators[i].update(batches[i])
    except Exception as exc:
        refused(i, exc)
    else:
        taken[i] = True


def _stacked(estimators: Sequence[Any], batches: Sequence[Any], idx: list[int],
             refused: Refused, taken: list[bool]) -> None:
    """Estimators ``idx`` (one block-window config): checked one by one, solved together."""
    cfg = estimators[idx[0]].config
    n, m = cfg.n, cfg.m
    max_windows = max(1, STACK_FLOATS // (n * n))
    items: list[_Item] = []
    windows = 0
    for i in idx:
        est = estimators[i]
        try:
            x = check_batch(batches[i], n, est.max_abs, est.kind)
        except Exception as exc:
            refused(i, exc)
            continue
        have = est._buf.shape[0]
        k = (have + x.shape[0]) // m
        if k > max_windows:                # BBRF._update splits it into chunks itself
            _single(estimators, batches, i, refused, taken)
            continue
        tot = _moments_update(est._tot_w, est._tot_mean, est._tot_scatter, x, 1.0, cfg.demean)
        if windows + k > max_windows:
            _commit(_solve(items, cfg), cfg, refused, taken)
            items, windows = [], 0
        items.append(_Item(i, est, x.shape[0], tot, np.concatenate([est._buf, x]) if have else x,
                           k))
        windows += k
    _commit(_solve(items, cfg), cfg, refused, taken)


class _Solved(NamedTuple):
    items: list[_Item]
    refused: list[_Item]
    with_windows: list[_Item]
    covs: np.ndarray
    accepted: np.ndarray
    lower: np.ndarray             # (K, n-1) window bounds
    upper: np.ndarray
    starts: np.ndarray            # first window of each estimator of with_windows
    counts: np.ndarray            # accepted, rejected (Maxcor), degenerate windows: (3, S)
    gamma: np.ndarray             # (S, n-1) running bounds after the windows
    mu: np.ndarray


def _solve(items: list[_Item], cfg: Any) -> _Solved:
    """The stacked work of one stack: finiteness, window covariances, boxes, bounds."""
    n, m = cfg.n, cfg.m
    empty = np.zeros((0, n - 1))
    if not items:
        return _Solved([], [], [], np.zeros((0, n, n)), np.zeros(0, bool), empty, empty,
                       np.zeros(0, np.intp), np.zeros((3, 0), np.intp), empty, empty)
    finite = np.isfinite(np.array([it.tot[2] for it in items])).all(axis=(1, 2))
    if cfg.demean:
        finite &= np.isfinite(np.array([it.tot[1] for it in items])).all(axis=1)
    bad = [it for it, ok in zip(items, finite, strict=True) if not ok]
    if bad:
        items = [it for it, ok in zip(items, finite, strict=True) if ok]
    full = [it for it in items if it.k]
    if not full:
        return _Solved(items, bad, [], np.zeros((0, n, n)), np.zeros(0, bool), empty, empty,
                       np.zeros(0, np.intp), np.zeros((3, 0), np.intp), empty, empty)
    parts = [it.buf[: it.k * m] for it in full]
    w = (np.concatenate(parts) if len(parts) > 1 else parts[0]).reshape(-1, m, n)
    if cfg.demean:
        w = w - w.mean(axis=1, keepdims=True)
    covs = np.matmul(np.swapaxes(w, 1, 2), w) / m                     # eq. 9
    noise = full[0].est._noise
    if noise is not None:
        covs = covs + noise
    usable, maxcor, lower, upper = window_boxes(covs, cfg.normalize)
    accepted = usable & maxcor if cfg.reject_maxcor else usable
    k = np.array([it.k for it in full], dtype=np.intp)
    starts = np.concatenate([[0], np.cumsum(k)[:-1]]).astype(np.intp)
    n_acc = np.add.reduceat(accepted.astype(np.intp), starts)
    n_usable = np.add.reduceat(usable.astype(np.intp), starts)
    counts = np.stack([n_acc, n_usable - n_acc, k - n_usable])
    lo = np.maximum.reduceat(np.where(accepted[:, None], lower, -np.inf), starts)   # eq. 11
    hi = np.minimum.reduceat(np.where(accepted[:, None], upper, np.inf), starts)    # eq. 12
    gamma = np.maximum(np.array([it.est._gamma for it in full]), lo)
    mu = np.minimum(np.array([it.est._mu for it in full]), hi)
    return _Solved(items, bad, full, covs, accepted, lower, upper, starts, counts, gamma, mu)


def _commit(s: _Solved, cfg: Any, refused: Refused, taken: list[bool]) -> None:
    """Write each estimator's new state (nothing here raises) and report the refused."""
    for it in s.refused:
        try:
            raise RowsError("rows overflow the covariance", code="degenerate")
        except RowsError as exc:
            refused(it.index, exc)
    m = cfg.m
    j = 0
    for it in s.items:
        est = it.est
        est._buf = it.buf[it.k * m:].copy()
        est._tot_w, est._tot_mean, est._tot_scatter = it.tot
        if it.k:
            n_acc, n_rej, n_deg = (int(v) for v in s.counts[:, j])
            first = int(s.starts[j])
            end = first + it.k
            est._windows += n_acc
            est._rejected += n_rej
            est._degenerate += n_deg
            est._last_cov = s.covs[end - 1].copy()
            est._has_last = True
            if n_acc:
                est._gamma = s.gamma[j].copy()
                est._mu = s.mu[j].copy()
                _extras(est, s, first, end, n_acc)
            j += 1
        est.samples += it.rows
        taken[it.index] = True


def _extras(est: Any, s: _Solved, first: int, end: int, n_acc: int) -> None:
    """The expiry ring or the robust sketch of one estimator, as ``BBRF._update`` feeds them."""
    ecfg = est.config
    if not ecfg.expiry and ecfg.intersection != "robust":
        return
    lo, hi = s.lower[first:end], s.upper[first:end]
    if n_acc != end - first:
        acc = s.accepted[first:end]
        lo, hi = lo[acc], hi[acc]
    if ecfg.expiry:
        est._ring_lo = np.concatenate([est._ring_lo, lo])[-ecfg.expiry:]
        est._ring_hi = np.concatenate([est._ring_hi, hi])[-ecfg.expiry:]
    else:
        est._sketch = _p2_feed(est._sketch, est._probs, np.hstack([lo, hi]))
