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
    _describe,
    _field,
    _noise_matrix,
)
from ._frisch_set import SMALL_BOX, box_volume, window_boxes
from ._moments import _moments_update
from ._p2_quantile import _p2_feed, _p2_init, _p2_value
from ._paper import bbrf_paper_rows, paper_noise_variances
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
        window, total = solved
        if window is not None and inputs[1] is self._last_cov:
            self._last_set = (self._last_cov, window)     # estimate()'s per-window cache
        ready = self.ready_estimate(total) if total is not None else None
        if ready is None:
            return self._finish(lambda: self._estimate(total))
        return self._finish(lambda: ready[0], finite=ready[1])

    @classmethod
    def update_many(cls, estimators: Sequence[Estimator], batches: Sequence[Any],
                    refused: Callable[[int, Exception], None]) -> list[bool]:
        """Block windows of all in stacked numpy calls (``_stacked``), the same states."""
        return update_many(estimators, batches, refused)

    def _estimate(self, total: Any = None) -> dict[str, Any]:
        ready = self.ready_estimate(total)
        return ready[0] if ready is not None else self._general_estimate(total)

    def ready_estimate(self, total: Any = None) -> tuple[dict[str, Any], bool] | None:
        """The estimate of the common state, built on Python floats; None for the rest.

        The common state: the strict intersection over every window [eq. 11-12],
        at least one accepted window, and bounded Frisch sets of the latest window
        and of the total covariance (``total``, solved here when None). Then the
        dict is :meth:`_general_estimate`'s, key for key and bit for bit (a test
        compares both on every state of the conformance streams), without its
        numpy calls: the publication passes build one per changed session. The
        flag says whether every number in it is finite (one sum of all of them:
        a NaN or an Inf makes it non-finite; an overflow only sends
        :meth:`Estimator._finish` to its exact check).
        """
        cfg = self.config
        if (not self._windows or not self._has_last or self._tot_w <= 0
                or cfg.intersection != "strict" or cfg.expiry or cfg.n - 1 > SMALL_BOX):
            return None
        fs = self._window_set()
        if not fs.bounded:
            return None
        tot = frisch_set(self._total_cov(), cfg.normalize) if total is None else total
        if not (tot.ok and tot.bounded):
            return None
        lo, hi = self._gamma.tolist(), self._mu.tolist()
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
            "windows": int(self._windows), "windows_rejected": int(self._rejected),
            "windows_degenerate": int(self._degenerate),
            "pending_rows": int(self._buf.shape[0]) if cfg.window == "block" else 0,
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

    def _general_estimate(self, total: Any = None) -> dict[str, Any]:
        """Every state (:meth:`ready_estimate` covers the common one, the same way)."""
        cfg = self.config
        n, k = cfg.n, cfg.normalize
        flags: list[str] = []
        out: dict[str, Any] = {
            "n": n,
            "m": cfg.m,
            "window": cfg.window,
            "intersection": cfg.intersection,
            "normalize": k,
            "coefficients": [i for i in range(n) if i != k],      # free_indices(n, k)
            "windows": int(self._windows),
            "windows_rejected": int(self._rejected),
            "windows_degenerate": int(self._degenerate),
            "pending_rows": int(self._buf.shape[0]) if cfg.window == "block" else 0,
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
        if self._has_last:                     # latest window, accepted or not
            fs = self._window_set()
            out.update(_describe(fs))
            if fs.bounded:
                out.update(window_lower=fs.lower.tolist(), window_upper=fs.upper.tolist(),
                           window_box_volume=fs.box_volume)
            if not fs.maxcor_one:
                flags.append("maxcor_not_one")
        if self._tot_w > 0:
            tot = frisch_set(self._total_cov(), k) if total is None else total
            if tot.ok and tot.bounded:
                out.update(total_simplex_volume=tot.simplex_volume,
                           total_box_volume=tot.box_volume,
                           total_maxcor_one=tot.maxcor_one)
        if self._windows == 0:
            if self._has_last:
                reason = (f"no window accepted yet ({self._rejected} rejected: Maxcor != 1, "
                          f"{self._degenerate} degenerate)")
                flags.append("no_window_accepted")
            else:
                need = cfg.m - self._buf.shape[0] if cfg.window == "block" else cfg.m - self.samples
                reason = f"waiting for the first window ({need} more rows)"
            out.update(ready=False, reason=reason)
            if flags:
                out["flags"] = flags
            return out
        strict_lo, strict_hi = self._strict_bounds()
        if cfg.intersection == "robust":
            lo, hi = self._robust_bounds()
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
