"""Kind ``bbrf``: the bounding-box recursive Frisch scheme [BBRF].

[BBRF] Massaroli et al., "A Novel Recursive Linear Estimator Based on the
       Frisch Scheme" (``papers/bbrf-bounding-box-recursive-frisch.txt``).
The robust intersection's streaming quantiles are in ``_p2_quantile``, the window
covariances [BBRF eq. 9] in ``_windows``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .._base import Config, Estimator
from .._errors import ConfigError, RowsError
from .._validate import check_bool, check_choice, check_float, check_int
from ._batch_sets import solve_sets
from ._common import (
    MAX_ABS,
    _check_noise_cov,
    _check_normalize,
    _field,
    _noise_matrix,
)
from ._frisch_set import window_boxes
from ._moments import _moments_update
from ._p2_quantile import _p2_feed, _p2_init, _p2_value
from ._paper import bbrf_paper_rows, paper_noise_variances
from ._report import general_estimate, ready_estimate
from ._single_set import frisch_set
from ._stacked import update_many
from ._windows import block_windows, sliding_windows


@dataclasses.dataclass
class BBRFConfig(Config):
    """Config of kind ``bbrf``."""

    n: int = dataclasses.field(metadata={"doc": "number of variables (row width), >= 2"})
    m: int = _field(20, "window length (rows per window covariance)")
    window: str = _field("block", "'block': non-overlapping windows of m rows (the paper); "
                                  "'sliding': a new window every row")
    noise_cov: tuple | None = _field(None, "known noise covariance added to every window "
                                           "covariance (n x n matrix or its diagonal)")
    normalize: int | None = _field(None, "index of the coefficient fixed to 1 "
                                         "(default n-1, the last)")
    demean: bool = _field(False, "false: window covariance X^T X / m about zero (the paper); "
                                 "true: about the window mean")
    intersection: str = _field("strict", "'strict': intersection of all window boxes "
                                         "(eq. 11-12); 'robust': per-coordinate quantiles")
    coverage: float = _field(0.95, "robust mode: lower = coverage-quantile of the window "
                                   "lower bounds, upper = (1-coverage)-quantile of the uppers")
    expiry: int = _field(0, "0: intersect every window since the start; k > 0: only the "
                            "last k accepted windows (follows slowly varying parameters)")
    reject_maxcor: bool = _field(True, "leave windows whose Maxcor != 1 (Kalman's test) out "
                                       "of the intersection")

    def validate(self) -> None:
        self.n = check_int("n", self.n, lo=2, hi=1000)
        self.m = check_int("m", self.m, lo=2, hi=10_000_000)
        self.window = check_choice("window", self.window, ("block", "sliding"))
        self.noise_cov = _check_noise_cov(self.noise_cov, self.n)
        self.normalize = _check_normalize(self.normalize, self.n)
        self.demean = check_bool("demean", self.demean)
        self.intersection = check_choice("intersection", self.intersection,
                                         ("strict", "robust"))
        self.coverage = check_float("coverage", self.coverage, lo=0.5, hi=1.0, lo_open=True)
        self.expiry = check_int("expiry", self.expiry, lo=0, hi=1_000_000)
        self.reject_maxcor = check_bool("reject_maxcor", self.reject_maxcor)
        need = self.n + int(self.demean)
        if self.noise_cov is None and self.m < need:
            extra = " + 1 with demean" if self.demean else ""
            raise ConfigError("m", f"must be >= {need} (n{extra}) without noise_cov, "
                                   "or every window covariance is singular")


class BBRF(Estimator):
    """Bounding-box recursive Frisch scheme: intersection of window simplex boxes.

    Each window of m rows gives a covariance ``Sigma(t_k) = X^T X / m``
    [BBRF eq. 9] (plus ``noise_cov``), its Frisch simplex (the n OLS vertices,
    eq. 6, 10) and the simplex bounding box ``[l(t_k), u(t_k)]``
    (Definition 3-4). The solution bounds are ``gamma = max l`` and
    ``mu = min u`` over the windows [BBRF eq. 11-13], the solution box
    ``T(t_k) = prod [gamma_i, mu_i]`` (Proposition 2) with volume eq. 15,
    non-increasing (Theorem 3); its centre is the point estimate.
    """

    kind = "bbrf"
    max_abs = MAX_ABS
    ConfigClass = BBRFConfig
    row_recursive = True
    plain_estimate = True
    columns = "x1..xn (n variables of the relation a1 x1 + ... + an xn = 0)"
    invalid_configs = [
        ({"n": 1}, "n"),
        ({"m": 1}, "m"),
        ({"m": 2, "noise_cov": None}, "m"),
        ({"window": "tumbling"}, "window"),
        ({"noise_cov": [1.0, 2.0]}, "noise_cov"),
        ({"noise_cov": [0.3, -0.1, 0.3]}, "noise_cov"),
        ({"noise_cov": [[1, 2, 0], [0, 1, 0], [0, 0, 1]]}, "noise_cov"),
        ({"noise_cov": [[1, 2, 0], [2, 1, 0], [0, 0, 1]]}, "noise_cov"),
        ({"noise_cov": "diag"}, "noise_cov"),
        ({"normalize": 5}, "normalize"),
        ({"demean": 1}, "demean"),
        ({"intersection": "loose"}, "intersection"),
        ({"coverage": 0.5}, "coverage"),
        ({"coverage": 1.01}, "coverage"),
        ({"expiry": -1}, "expiry"),
        ({"reject_maxcor": "no"}, "reject_maxcor"),
    ]
    config: BBRFConfig

    @property
    def width(self) -> int:
        return self.config.n

    # ------------------------------------------------------------------ state
    def _init_state(self) -> None:
        cfg = self.config
        n = cfg.n
        self._noise = _noise_matrix(cfg.noise_cov)
        self._probs = np.concatenate([np.full(n - 1, cfg.coverage),
                                      np.full(n - 1, 1.0 - cfg.coverage)])
        self._buf = np.zeros((0, n))          # block: pending rows; sliding: last <= m rows
        self._s2 = np.zeros((n, n))           # sliding: sum y y^T of the current window
        self._s1 = np.zeros(n)                # sliding: sum y (y = x - shift)
        self._shift = np.zeros(n)
        self._gamma = np.full(n - 1, -np.inf)  # eq. 11
        self._mu = np.full(n - 1, np.inf)      # eq. 12
        self._windows = 0
        self._rejected = 0
        self._degenerate = 0
        self._last_cov = np.zeros((n, n))
        self._has_last = False
        self._tot_w = 0.0
        self._tot_mean = np.zeros(n)
        self._tot_scatter = np.zeros((n, n))
        self._sketch = _p2_init(2 * n - 2)
        self._ring_lo = np.zeros((0, n - 1))   # expiry: bounds of the last accepted windows
        self._ring_hi = np.zeros((0, n - 1))
        self._last_set: tuple[np.ndarray, Any] | None = None   # (_last_cov, its set): a cache

    def _get_state(self) -> dict[str, Any]:
        return {
            "buf": self._buf.copy(),
            "s2": self._s2.copy(),
            "s1": self._s1.copy(),
            "shift": self._shift.copy(),
            "gamma": self._gamma.copy(),
            "mu": self._mu.copy(),
            "windows": int(self._windows),
            "rejected": int(self._rejected),
            "degenerate": int(self._degenerate),
            "last_cov": self._last_cov.copy(),
            "has_last": bool(self._has_last),
            "tot_w": float(self._tot_w),
            "tot_mean": self._tot_mean.copy(),
            "tot_scatter": self._tot_scatter.copy(),
            "p2_exact": self._sketch["exact"].copy(),
            "p2_q": self._sketch["q"].copy(),
            "p2_pos": self._sketch["pos"].copy(),
            "p2_want": self._sketch["want"].copy(),
            "p2_count": int(self._sketch["count"]),
            "ring_lo": self._ring_lo.copy(),
            "ring_hi": self._ring_hi.copy(),
        }

    def _set_state(self, data: dict[str, Any]) -> None:
        n = self.config.n

        def arr(key: str, shape: tuple[int, ...]) -> np.ndarray:
            return np.array(data[key], dtype=np.float64).reshape(shape)

        self._buf = arr("buf", (-1, n))
        self._s2 = arr("s2", (n, n))
        self._s1 = arr("s1", (n,))
        self._shift = arr("shift", (n,))
        self._gamma = arr("gamma", (n - 1,))
        self._mu = arr("mu", (n - 1,))
        self._windows = int(data["windows"])
        self._rejected = int(data["rejected"])
        self._degenerate = int(data["degenerate"])
        self._last_cov = arr("last_cov", (n, n))
        self._has_last = bool(data["has_last"])
        self._tot_w = float(data["tot_w"])
        self._tot_mean = arr("tot_mean", (n,))
        self._tot_scatter = arr("tot_scatter", (n, n))
        s = 2 * n - 2
        self._sketch = {"exact": arr("p2_exact", (s, -1)), "q": arr("p2_q", (s, 5)),
                        "pos": arr("p2_pos", (s, 5)), "want": arr("p2_want", (s, 5)),
                        "count": int(data["p2_count"])}
        self._ring_lo = arr("ring_lo", (-1, n - 1))
        self._ring_hi = arr("ring_hi", (-1, n - 1))

    # ---------------------------------------------------------------- windows
    def _window_state(self) -> dict[str, np.ndarray]:
        return {"buf": self._buf, "s2": self._s2, "s1": self._s1, "shift": self._shift}

    def _sliding_windows(self, win: dict[str, np.ndarray], t0: int, x: np.ndarray
                         ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        return sliding_windows(win, t0, x, self.config.m, self.config.demean)

    # ----------------------------------------------------------------- update
    #: At most this many floats of window covariances are stacked at once
    #: (a sliding window per row at n = 100 would otherwise need 80 kB a row).
    _STACK_FLOATS = 2_000_000

    def _update(self, x: np.ndarray) -> None:
        cfg = self.config
        n = cfg.n
        tot = _moments_update(self._tot_w, self._tot_mean, self._tot_scatter, x, 1.0, cfg.demean)
        if not (np.isfinite(tot[1]).all() and np.isfinite(tot[2]).all()):
            raise RowsError("rows overflow the covariance", code="degenerate")
        # ---- nothing below raises; computed into locals, then committed
        win = self._window_state()
        gamma, mu = self._gamma, self._mu
        windows, rejected, degenerate = self._windows, self._rejected, self._degenerate
        last_cov, has_last = self._last_cov, self._has_last
        sketch, ring_lo, ring_hi = self._sketch, self._ring_lo, self._ring_hi
        per_chunk = max(1, self._STACK_FLOATS // (n * n))        # windows per chunk
        if cfg.window == "block":
            per_chunk *= cfg.m                                  # rows per chunk
        t0 = self.samples
        for start in range(0, x.shape[0], per_chunk):
            part = x[start: start + per_chunk]
            if cfg.window == "block":
                covs, win = block_windows(win, part, cfg.m, cfg.demean)
            else:
                covs, win = self._sliding_windows(win, t0 + start, part)
            if not covs.shape[0]:
                continue
            if self._noise is not None:
                covs = covs + self._noise
            usable, maxcor, w_lo, w_hi = window_boxes(covs, cfg.normalize)
            accepted = usable & maxcor if cfg.reject_maxcor else usable
            n_acc = int(accepted.sum())
            degenerate += int((~usable).sum())
            rejected += int((usable & ~accepted).sum())
            windows += n_acc
            last_cov = covs[-1].copy()
            has_last = True
            if not n_acc:
                continue
            lo = w_lo if n_acc == covs.shape[0] else w_lo[accepted]
            hi = w_hi if n_acc == covs.shape[0] else w_hi[accepted]
            gamma = np.maximum(gamma, lo.max(axis=0))
            mu = np.minimum(mu, hi.min(axis=0))
            if cfg.expiry:
                ring_lo = np.concatenate([ring_lo, lo])[-cfg.expiry:]
                ring_hi = np.concatenate([ring_hi, hi])[-cfg.expiry:]
            elif cfg.intersection == "robust":
                sketch = _p2_feed(sketch, self._probs, np.hstack([lo, hi]))
        self._buf, self._s2, self._s1, self._shift = win["buf"], win["s2"], win["s1"], win["shift"]
        self._tot_w, self._tot_mean, self._tot_scatter = tot
        self._gamma, self._mu = gamma, mu
        self._windows, self._rejected, self._degenerate = windows, rejected, degenerate
        self._last_cov, self._has_last = last_cov, has_last
        self._sketch, self._ring_lo, self._ring_hi = sketch, ring_lo, ring_hi

    # --------------------------------------------------------------- estimate
    def _strict_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self.config.expiry:
            return self._ring_lo.max(axis=0), self._ring_hi.min(axis=0)
        return self._gamma.copy(), self._mu.copy()

    def _robust_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n1 = self.config.n - 1
        if self.config.coverage == 1.0:          # the 1-quantile of the lowers is their max
            return self._strict_bounds()
        if self.config.expiry:
            c = self.config.coverage
            return (np.quantile(self._ring_lo, c, axis=0),
                    np.quantile(self._ring_hi, 1.0 - c, axis=0))
        q = _p2_value(self._sketch, self._probs)
        return q[:n1], q[n1:]

    def _window_set(self) -> Any:
        """Frisch set of the latest window, solved once per window (not per estimate)."""
        cached = self._last_set
        if cached is not None and cached[0] is self._last_cov:
            return cached[1]
        fs = frisch_set(self._last_cov, self.config.normalize)
        self._last_set = (self._last_cov, fs)
        return fs

    def _total_cov(self) -> np.ndarray:
        cov = self._tot_scatter / self._tot_w
        return cov if self._noise is None else cov + self._noise

    def batch_inputs(self) -> tuple[int, np.ndarray | None, np.ndarray | None]:
        """``(normalize, latest window covariance, total covariance)``; the window is
        None when its Frisch set is already cached, the total when no row came yet."""
        cached = self._last_set
        window = (self._last_cov if self._has_last and
                  (cached is None or cached[0] is not self._last_cov) else None)
        return (self.config.normalize, window,
                self._total_cov() if self._tot_w > 0 else None)

    @classmethod
    def solve_batch(cls, inputs: Sequence[tuple]) -> list[tuple[Any, Any]]:
        """The Frisch sets [eq. 5-8] of every window and total covariance in ``inputs``,
        stacked per shape (:func:`solve_sets`): ``(window set, total set)`` per input."""
        return solve_sets(inputs)

    def estimate_solved(self, inputs: tuple, solved: tuple[Any, Any]) -> dict[str, Any]:
        """``estimate()`` with the sets ``solve_batch`` gave for ``inputs``; the window's
        set is cached only if it is still this estimator's latest window."""
        window, total = solved
        if window is not None and inputs[1] is self._last_cov:
            self._last_set = (self._last_cov, window)     # estimate()'s per-window cache
        ready = ready_estimate(self, total) if total is not None else None
        if ready is None:         # not the common state: the general dict, without a 2nd try
            return self._finish(lambda: general_estimate(self, total))
        return self._finish(lambda: ready[0], finite=ready[1])

    @classmethod
    def update_many(cls, estimators: Sequence[Estimator], batches: Sequence[Any],
                    refused: Callable[[int, Exception], None]) -> list[bool]:
        """Block windows of all in stacked numpy calls (``_stacked``), the same states."""
        return update_many(estimators, batches, refused)

    def _estimate(self, total: Any = None) -> dict[str, Any]:
        ready = ready_estimate(self, total)
        return ready[0] if ready is not None else general_estimate(self, total)

    def ready_estimate(self, total: Any = None) -> tuple[dict[str, Any], bool] | None:
        """The common state's estimate on Python floats, and whether it is all finite;
        None for any other state (:func:`._report.ready_estimate`)."""
        return ready_estimate(self, total)

    # ------------------------------------------------------------- simulation
    @classmethod
    def example_config(cls) -> dict[str, Any]:
        """The paper's experiment: n = 3, m = 20, delta = 0.3 added analytically."""
        return {"n": 3, "m": 20, "noise_cov": paper_noise_variances(3, 0.3)}

    @classmethod
    def simulate(cls, config: dict[str, Any], n_rows: int, rng: np.random.Generator) -> np.ndarray:
        """The BBRF paper's model (:func:`bbrf_paper_rows`).

        Exact rows when the config adds the noise analytically (``noise_cov``
        given, as in the paper), otherwise rows with real Gaussian noise of
        variance 0.3 * var(x_i).
        """
        noisy = config.get("noise_cov") is None
        return bbrf_paper_rows(n_rows, rng, delta=0.3, noise=noisy, n=int(config["n"]))
