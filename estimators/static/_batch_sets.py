"""Frisch sets of many small covariance matrices in a few numpy calls: :func:`frisch_sets`.

The Python-float path of :func:`frisch_set` (``_single_set._small_set``) spends
its time in interpreter overhead, ~100 float operations per 3 x 3 matrix. Here
the same operations run in the same order on ``(B,)`` arrays, one numpy call
per operation for the whole stack, so every result is bit for bit what
:func:`frisch_set` gives for each matrix: IEEE addition, multiplication,
division and square root round the same in numpy as on Python floats, and the
logarithms and the exponential of the volume stay on :mod:`math`, per matrix.
A matrix that the fast path leaves to numpy (ill-conditioned, not finite, see
``SMALL_MIN_COND``) is solved by :func:`frisch_set` itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ._single_set import SMALL_MIN_COND, SMALL_N, FrischSet, frisch_set

__all__ = ["frisch_sets", "solve_sets"]


def frisch_sets(covs: np.ndarray, normalize: int) -> list[FrischSet]:
    """``[frisch_set(c, normalize) for c in covs]`` for a ``(B, n, n)`` stack, batched."""
    covs = np.asarray(covs, dtype=np.float64)
    b, n = covs.shape[0], covs.shape[-1]
    if n > SMALL_N or b < 2:
        return [frisch_set(c, normalize) for c in covs]
    with np.errstate(all="ignore"):
        ok, chol_diag, p = _inverse_stack(covs)
        out = _sets(ok, chol_diag, p, n, normalize)
    return [fs if fs is not None else frisch_set(covs[i], normalize)
            for i, fs in enumerate(out)]


def _inverse_stack(covs: np.ndarray) -> tuple[np.ndarray, list, list]:
    """``_inverse_small`` on a stack: ok mask, Cholesky diagonals and ``P`` entries.

    ``c[i][j]`` and the results are ``(B,)`` arrays; the operations and their
    order are those of ``_inverse_small`` (and of ``_inverse3``, its n = 3 form).
    """
    n = covs.shape[-1]
    c = [[covs[:, i, j] for j in range(n)] for i in range(n)]
    ok = np.isfinite(covs).all(axis=(1, 2))
    zero = np.zeros(covs.shape[0])
    chol = [[zero] * n for _ in range(n)]
    for i in range(n):
        ci, li = c[i], chol[i]
        for j in range(i):
            lj = chol[j]
            acc = ci[j]
            for t in range(j):
                acc = acc - li[t] * lj[t]
            li[j] = acc / lj[j]
        acc = ci[i]
        for t in range(i):
            acc = acc - li[t] * li[t]
        ok &= (acc >= SMALL_MIN_COND * ci[i]) & (acc > 0.0)
        li[i] = np.sqrt(acc)
    inv_l = [[zero] * n for _ in range(n)]
    for j in range(n):
        inv_l[j][j] = 1.0 / chol[j][j]
        for i in range(j + 1, n):
            li = chol[i]
            acc = zero
            for t in range(j, i):
                acc = acc - li[t] * inv_l[t][j]
            inv_l[i][j] = acc / li[i]
    p = [[zero] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            acc = inv_l[i][i] * inv_l[i][j]          # 0.0 + x is x: the same sum
            for t in range(i + 1, n):
                acc = acc + inv_l[t][i] * inv_l[t][j]
            p[i][j] = p[j][i] = acc
    return ok, [chol[i][i] for i in range(n)], p


def _sets(ok: np.ndarray, chol_diag: list, p: list, n: int, normalize: int
          ) -> list[FrischSet | None]:
    """The rest of ``_small_set`` on the stack; None where it would return None."""
    diag_p = [p[i][i] for i in range(n)]
    for v in diag_p:
        ok &= np.isfinite(v) & (v > 0.0)
    d = [np.sqrt(v) for v in diag_p]
    s = [np.sign(v) for v in p[0]]
    margin = np.full(ok.shape, np.inf)
    for i in range(n):
        for j in range(n):
            dd = d[i] * d[j]
            ok &= np.abs(p[i][j]) >= SMALL_MIN_COND * dd
            margin = np.minimum(margin, p[i][j] * (s[i] * s[j]) / dd)
    free = [i for i in range(n) if i != normalize]
    piv = [p[j][normalize] for j in range(n)]
    vertices = np.stack([np.stack([p[j][i] / piv[j] for i in free], axis=-1)
                         for j in range(n)], axis=1)          # (B, n, n-1)
    lower, upper = vertices.min(axis=1), vertices.max(axis=1)
    box = np.ones(ok.shape)
    for i in range(n - 1):
        box = box * np.maximum(upper[:, i] - lower[:, i], 0.0)
    max_noise = np.stack([1.0 / v for v in diag_p], axis=-1)
    lg = math.lgamma(n)
    log, exp = math.log, math.exp
    pivs = np.abs(np.stack(piv, axis=-1)).tolist()
    chols = np.stack(chol_diag, axis=-1).tolist()
    margins, boxes = margin.tolist(), box.tolist()      # the same floats as float(x[k])
    out: list[FrischSet | None] = []
    for k, good in enumerate(ok.tolist()):
        if not good:
            out.append(None)
            continue
        log_piv = 0.0
        for v in pivs[k]:
            log_piv += log(v)
        log_det = 0.0
        for v in chols[k]:
            log_det += log(v)
        log_vol = -lg - 2.0 * log_det - log_piv
        if not log_vol < 700.0:
            out.append(None)
            continue
        mk = margins[k]
        out.append(FrischSet(True, True, vertices[k], lower[k], upper[k], max_noise[k],
                             exp(log_vol), boxes[k], mk > 0.0, mk))
    return out


def solve_sets(inputs: Sequence[tuple[int, np.ndarray | None, np.ndarray | None]]
               ) -> list[tuple[FrischSet | None, FrischSet | None]]:
    """``(frisch_set(window), frisch_set(total))`` for every ``(normalize, window, total)``
    (``BBRF.batch_inputs``; None stays None), in one :func:`frisch_sets` call per
    normalisation, width and role: covariances of one shape share the stacked solve."""
    out: list[list[FrischSet | None]] = [[None, None] for _ in inputs]
    groups: dict[tuple[int, int, int], list[int]] = {}
    for i, (k, window, total) in enumerate(inputs):
        for role, cov in ((0, window), (1, total)):
            if cov is not None:
                groups.setdefault((role, k, cov.shape[-1]), []).append(i)
    for (role, k, _), members in groups.items():
        sets = frisch_sets(np.stack([inputs[i][1 + role] for i in members]), k)
        for i, fs in zip(members, sets, strict=True):
            out[i][role] = fs
    return [(w, t) for w, t in out]
