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
from typing import Any

import numpy as np

from ._single_set import SMALL_MIN_COND, SMALL_N, FrischSet, frisch_set

__all__ = ["bbrf_estimates", "frisch_sets"]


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
        mk = float(margin[k])
        out.append(FrischSet(ok=True, bounded=True, vertices=vertices[k], lower=lower[k],
                             upper=upper[k], max_noise=max_noise[k],
                             simplex_volume=exp(log_vol), box_volume=float(box[k]),
                             maxcor_one=mk > 0.0, maxcor_margin=mk))
    return out


def bbrf_estimates(ests: Sequence[Any]) -> list[dict[str, Any]]:
    """``[e.estimate() for e in ests]`` for ``bbrf`` estimators, their sets batched.

    Estimators of one ``(n, normalize, noise_cov)`` share the stacked solves:
    the Frisch set of each latest window not solved yet (kept in the
    estimator's per-window cache, as ``estimate()`` keeps it) and of each
    total covariance. The rest of each estimate is the estimator's own code.
    """
    groups: dict[tuple, list[Any]] = {}
    for e in ests:
        cfg = e.config
        groups.setdefault((cfg.n, cfg.normalize, cfg.noise_cov), []).append(e)
    totals: dict[int, FrischSet] = {}
    for (_, k, _), group in groups.items():
        stale = [e for e in group if e._has_last and
                 (e._last_set is None or e._last_set[0] is not e._last_cov)]
        if stale:
            sets = frisch_sets(np.stack([e._last_cov for e in stale]), k)
            for e, fs in zip(stale, sets, strict=True):
                e._last_set = (e._last_cov, fs)
        fed = [e for e in group if e._tot_w > 0]
        if fed:
            sets = frisch_sets(np.stack([e._total_cov() for e in fed]), k)
            totals.update(zip(map(id, fed), sets, strict=True))
    return [e._finish(lambda e=e: e._estimate(totals.get(id(e)))) for e in ests]
