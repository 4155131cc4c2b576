"""What a ``bbrf`` estimate reports: the dict of one :class:`._bbrf.BBRF` state.

:func:`general_estimate` covers every state: the intersected box [BBRF eq.
11-12] with its volume [eq. 15], the latest window's Frisch set [eq. 5-8] and
the total covariance's, the robust quantile box and the not-ready reasons.
:func:`ready_estimate` covers the common state on Python floats, the same dict
key for key and bit for bit (the publication passes build one per changed
session; ``tests/estimators/test_bbrf_ready.py`` compares both).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ._common import _describe
from ._frisch_set import SMALL_BOX, box_volume
from ._single_set import FrischSet, frisch_set

if TYPE_CHECKING:
    from ._bbrf import BBRF


def ready_estimate(est: BBRF, total: FrischSet | None = None
                   ) -> tuple[dict[str, Any], bool] | None:
    """The estimate of the common state, built on Python floats; None for the rest.

    The common state: the strict intersection over every window [eq. 11-12],
    at least one accepted window, and bounded Frisch sets of the latest window
    and of the total covariance (``total``, solved here when None). Then the
    dict is :func:`general_estimate`'s, key for key and bit for bit (a test
    compares both on every state of the conformance streams), without its
    numpy calls: the publication passes build one per changed session. The
    flag says whether every number in it is finite (one sum of all of them:
    a NaN or an Inf makes it non-finite; an overflow only sends
    :meth:`Estimator._finish` to its exact check).
    """
    cfg = est.config
    if (not est._windows or not est._has_last or est._tot_w <= 0
            or cfg.intersection != "strict" or cfg.expiry or cfg.n - 1 > SMALL_BOX):
        return None
    fs = est._window_set()
    if not fs.bounded:
        return None
    tot = frisch_set(est._total_cov(), cfg.normalize) if total is None else total
    if not (tot.ok and tot.bounded):
        return None
    lo, hi = est._gamma.tolist(), est._mu.tolist()
    empty_coords = [i for i, (a, b) in enumerate(zip(lo, hi, strict=True)) if a > b]
    center = [0.5 * (a + b) for a, b in zip(lo, hi, strict=True)]
    volume = 1.0                       # box_volume's small-box product [eq. 15]
    for a, b in zip(lo, hi, strict=True):
        volume *= max(b - a, 0.0)
    vertices = fs.vertices.tolist()
    max_noise = fs.max_noise.tolist()
    w_lo, w_hi = fs.lower.tolist(), fs.upper.tolist()
    margin = float(fs.maxcor_margin)
    k = cfg.normalize
    out: dict[str, Any] = {
        "n": cfg.n, "m": cfg.m, "window": cfg.window, "intersection": cfg.intersection,
        "normalize": k, "coefficients": [i for i in range(cfg.n) if i != k],
        "windows": int(est._windows), "windows_rejected": int(est._rejected),
        "windows_degenerate": int(est._degenerate),
        "pending_rows": int(est._buf.shape[0]) if cfg.window == "block" else 0,
        "lower": lo, "upper": hi, "center": center, "box_volume": volume,
        "empty": bool(empty_coords), "empty_coords": empty_coords,
        "simplex_volume": fs.simplex_volume, "vertices": vertices,
        "maxcor_one": bool(fs.maxcor_one), "maxcor_margin": margin,
        "max_noise_variances": max_noise, "window_lower": w_lo, "window_upper": w_hi,
        "window_box_volume": fs.box_volume, "total_simplex_volume": tot.simplex_volume,
        "total_box_volume": tot.box_volume, "total_maxcor_one": tot.maxcor_one,
        "ready": True,
    }
    flags = []
    if not fs.maxcor_one:
        flags.append("maxcor_not_one")
    if empty_coords:
        flags.append("empty_box")
    if flags:
        out["flags"] = flags
    total_sum = (sum(lo) + sum(hi) + sum(center) + volume + fs.simplex_volume
                 + sum(map(sum, vertices)) + margin + sum(max_noise) + sum(w_lo)
                 + sum(w_hi) + fs.box_volume + tot.simplex_volume + tot.box_volume)
    return out, total_sum - total_sum == 0.0


def general_estimate(est: BBRF, total: FrischSet | None = None) -> dict[str, Any]:
    """Every state (:func:`ready_estimate` covers the common one, the same way)."""
    cfg = est.config
    n, k = cfg.n, cfg.normalize
    flags: list[str] = []
    out: dict[str, Any] = {
        "n": n,
        "m": cfg.m,
        "window": cfg.window,
        "intersection": cfg.intersection,
        "normalize": k,
        "coefficients": [i for i in range(n) if i != k],      # free_indices(n, k)
        "windows": int(est._windows),
        "windows_rejected": int(est._rejected),
        "windows_degenerate": int(est._degenerate),
        "pending_rows": int(est._buf.shape[0]) if cfg.window == "block" else 0,
        "lower": None, "upper": None, "center": None, "box_volume": None,
        "empty": False, "empty_coords": [],
        "simplex_volume": None, "vertices": None, "maxcor_one": False,
        "maxcor_margin": None, "max_noise_variances": None,
        "window_lower": None, "window_upper": None, "window_box_volume": None,
        "total_simplex_volume": None, "total_box_volume": None, "total_maxcor_one": False,
    }
    if cfg.intersection == "robust":
        out.update(strict_lower=None, strict_upper=None, strict_empty=False,
                   strict_box_volume=None)
    if est._has_last:                     # latest window, accepted or not
        fs = est._window_set()
        out.update(_describe(fs))
        if fs.bounded:
            out.update(window_lower=fs.lower.tolist(), window_upper=fs.upper.tolist(),
                       window_box_volume=fs.box_volume)
        if not fs.maxcor_one:
            flags.append("maxcor_not_one")
    if est._tot_w > 0:
        tot = frisch_set(est._total_cov(), k) if total is None else total
        if tot.ok and tot.bounded:
            out.update(total_simplex_volume=tot.simplex_volume,
                       total_box_volume=tot.box_volume,
                       total_maxcor_one=tot.maxcor_one)
    if est._windows == 0:
        if est._has_last:
            reason = (f"no window accepted yet ({est._rejected} rejected: Maxcor != 1, "
                      f"{est._degenerate} degenerate)")
            flags.append("no_window_accepted")
        else:
            need = cfg.m - est._buf.shape[0] if cfg.window == "block" else cfg.m - est.samples
            reason = f"waiting for the first window ({need} more rows)"
        out.update(ready=False, reason=reason)
        if flags:
            out["flags"] = flags
        return out
    strict_lo, strict_hi = est._strict_bounds()
    if cfg.intersection == "robust":
        lo, hi = est._robust_bounds()
        s_lo, s_hi = strict_lo.tolist(), strict_hi.tolist()
        out.update(strict_lower=s_lo, strict_upper=s_hi,
                   strict_empty=any(a > b for a, b in zip(s_lo, s_hi, strict=True)),
                   strict_box_volume=float(box_volume(strict_lo, strict_hi)))
    else:
        lo, hi = strict_lo, strict_hi
    lo_l, hi_l = lo.tolist(), hi.tolist()
    empty_coords = [i for i, (a, b) in enumerate(zip(lo_l, hi_l, strict=True)) if a > b]
    out.update(
        ready=True,
        lower=lo_l,
        upper=hi_l,
        center=[0.5 * (a + b) for a, b in zip(lo_l, hi_l, strict=True)],
        box_volume=float(box_volume(lo, hi)),
        empty=bool(empty_coords),
        empty_coords=empty_coords,
    )
    if empty_coords:
        flags.append("empty_box")
    if flags:
        out["flags"] = flags
    return out
