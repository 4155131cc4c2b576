"""Benchmarks of kinds ``bbrf`` and ``frisch`` against the papers' literal formulations.

``bbrf``: one window update of the kind (many windows of a block through
stacked numpy calls, vertices from one factorisation) against the BBRF paper
as written, per window: the window covariance, n determinant ratios
``det Sigma / det Sigma_j`` [eq. 6] and n SVD null spaces [eq. 10], Kalman's
sign test on ``Sigma^-1`` and the bound updates [eq. 11-12].

``frisch``: covariance accumulation against the normalised-gain recursion
[RFS eq. 25-26] row by row, and update + estimate of one row against that
recursion plus the literal solution set.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._registry import create
from ..bench import Case
from ._closed_form import window_boxes_closed
from ._frisch_set import MIN_PIVOT, window_boxes_lapack
from ._paper import bbrf_paper_rows, paper_noise_variances
from ._reference import reference_vertices


def naive_window(rows: np.ndarray, noise: np.ndarray | None, normalize: int,
                 gamma: np.ndarray, mu: np.ndarray) -> bool:
    """One BBRF iteration as the paper writes it; updates gamma, mu in place.

    Returns whether the window was accepted (Kalman's test passed).
    """
    m = rows.shape[0]
    cov = rows.T @ rows / m
    if noise is not None:
        cov = cov + noise
    vertices, _ = reference_vertices(cov, normalize)      # eq. 6 + eq. 10, per vertex
    p = np.linalg.inv(cov)
    s = np.sign(p[0])
    if not (p * np.outer(s, s) > 0).all():                # Kalman's test (GDS Theorem 2)
        return False
    np.maximum(gamma, vertices.min(axis=0), out=gamma)    # eq. 11
    np.minimum(mu, vertices.max(axis=0), out=mu)          # eq. 12
    return True


def _bbrf_case(n: int, m: int, windows: int, base_windows: int, window: str = "block",
               intersection: str = "strict") -> Case:
    rng = np.random.default_rng(n)
    noise_diag = paper_noise_variances(n, 0.3)
    cfg = {"n": n, "m": m, "noise_cov": noise_diag, "window": window,
           "intersection": intersection}
    per_call = windows if window == "block" else windows      # sliding: one window per row
    rows = bbrf_paper_rows(per_call * (m if window == "block" else 1) + m, rng,
                           noise=False, n=n)
    est = create("bbrf", **cfg)
    est.update(rows[:m])                                     # fill the first window
    batch = rows[m:]

    def run() -> int:
        est.update(batch)
        return per_call

    noise = np.diag(noise_diag)
    gamma = np.full(n - 1, -np.inf)
    mu = np.full(n - 1, np.inf)
    base_rows = bbrf_paper_rows(base_windows * m, rng, noise=False, n=n)
    if window == "block":
        base_windows_rows = base_rows.reshape(base_windows, m, n)
    else:
        base_windows_rows = np.lib.stride_tricks.sliding_window_view(
            base_rows, m, axis=0).transpose(0, 2, 1)[:base_windows]

    def baseline() -> int:
        for w in base_windows_rows:
            naive_window(w, noise, n - 1, gamma, mu)
        return base_windows

    label = f"n={n} m={m} {window}"
    if intersection != "strict":
        label += f" {intersection}"
    return Case(kind="bbrf", size=label, run=run, baseline=baseline,
                baseline_name="paper: det ratio (eq. 6) + SVD null space (eq. 10) per vertex",
                group="static",
                note=f"us per window; {per_call} windows per update call")


def _frisch_batch_case(n: int, rows_per_call: int) -> Case:
    rng = np.random.default_rng(100 + n)
    x = bbrf_paper_rows(rows_per_call, rng, noise=True, n=n)
    est = create("frisch", n=n, forgetting=0.999)

    def run() -> int:
        est.update(x)
        return rows_per_call

    lam = 0.999
    state = {"cov": np.zeros((n, n)), "gain": 1.0 / lam}   # so that gamma_1 = 1

    def baseline() -> int:
        cov, gain = state["cov"], state["gain"]
        for row in x:                                        # RFS eq. 25-26, one row at a time
            gain = gain / (lam + gain)
            cov = cov + gain * (np.outer(row, row) - cov)
        state["cov"], state["gain"] = cov, gain
        return rows_per_call

    return Case(kind="frisch", size=f"n={n} batch of {rows_per_call}", run=run,
                baseline=baseline, baseline_name="RFS eq. 25-26 row by row", group="static",
                note="us per row (covariance accumulation, forgetting 0.999)")


def _frisch_serve_case(n: int) -> Case:
    rng = np.random.default_rng(200 + n)
    x = bbrf_paper_rows(4 * n + 1000, rng, noise=True, n=n)
    est = create("frisch", n=n)
    est.update(x[: 4 * n])
    rows = x[4 * n:]
    idx = {"i": 0}
    cov0 = est.covariance()
    state = {"cov": cov0.copy(), "count": float(4 * n)}

    def run() -> int:
        i = idx["i"] = (idx["i"] + 1) % rows.shape[0]
        est.update(rows[i: i + 1])
        est.estimate()
        return 1

    def baseline() -> int:
        i = idx["i"]
        row = rows[i]
        state["count"] += 1.0
        cov = state["cov"] = state["cov"] + (np.outer(row, row) - state["cov"]) / state["count"]
        vertices, _ = reference_vertices(cov, n - 1)
        p = np.linalg.inv(cov)
        s = np.sign(p[0])
        bool((p * np.outer(s, s) > 0).all())
        vertices.min(axis=0), vertices.max(axis=0)
        return 1

    return Case(kind="frisch", size=f"n={n} update+estimate per row", run=run,
                baseline=baseline,
                baseline_name="eq. 25 step + det ratio/SVD per vertex + inverse",
                group="static", note="us per row, estimate after every row")


def _boxes_case(n: int, windows: int) -> Case:
    """The boxes of a stack of windows [BBRF eq. 6, 10]: closed form against LAPACK."""
    rng = np.random.default_rng(n)
    w = bbrf_paper_rows(windows * 20, rng, n=n).reshape(windows, 20, n)
    covs = np.matmul(np.swapaxes(w, 1, 2), w) / 20

    def run() -> int:
        window_boxes_closed(covs, n - 1, MIN_PIVOT)
        return windows

    def baseline() -> int:
        window_boxes_lapack(covs, n - 1)
        return windows

    return Case(kind="bbrf", size=f"n={n} window boxes, {windows} windows", run=run,
                baseline=baseline,
                baseline_name="stacked LAPACK: Cholesky rank guard + inverse per window",
                group="static", note="us per window; cofactors in closed form (n <= 3)")


def cases(quick: bool = False) -> list[Case]:
    sizes: list[tuple[int, int, int, int]] = [   # n, m, windows per call, baseline windows
        (3, 20, 500, 100),
        (10, 20, 200, 20),
        (20, 40, 100, 5),
        (40, 80, 50, 2),
    ]
    if quick:
        sizes = [sizes[0], sizes[-1]]
    out: list[Case] = [_bbrf_case(n, m, k, b) for n, m, k, b in sizes]
    out.append(_bbrf_case(3, 20, 500, 100, window="sliding"))
    out.append(_bbrf_case(40, 80, 100, 2, window="sliding"))
    out.append(_bbrf_case(3, 20, 500, 100, intersection="robust"))
    out.append(_boxes_case(3, 20_000))
    if not quick:
        out.append(_boxes_case(2, 20_000))
    if not quick:
        out.append(_bbrf_case(40, 80, 50, 2, intersection="robust"))
    makers: list[Callable[[], Case]] = [
        lambda: _frisch_batch_case(3, 1000),
        lambda: _frisch_serve_case(3),
        lambda: _frisch_serve_case(40),
    ]
    if not quick:
        makers.insert(1, lambda: _frisch_batch_case(40, 1000))
    out += [make() for make in makers]
    return out
