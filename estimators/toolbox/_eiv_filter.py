"""Errors-in-variables interpolation and filtering for a known model and noise.

Guidorzi, Diversi and Soverini, "Some issues on errors-in-variables
identification", Part III, "EIV Interpolation" and "EIV Filtering", eq. 18-35
(after Guidorzi, Diversi and Soverini 2002, 2003; Diversi, Guidorzi and
Soverini 2003, 2005c; Markovsky and De Moor 2005).

Model (eq. 18-19), with known ``alpha_1..alpha_n``, ``beta_1..beta_{n+1}``::

    y^(t+n) = sum_{k=1..n} alpha_k y^(t+k-1) + sum_{k=1..n+1} beta_k u^(t+k-1)
    u(t) = u^(t) + u~(t),   y(t) = y^(t) + y~(t)

and white noise ``[y~, u~]`` with the known covariance
``[[sigma_y, sigma_yu], [sigma_yu, sigma_u]]`` (variances; correlated noise
allowed, eq. 25).

*Interpolation* (Problem 1) is the constrained ML estimate (eq. 24)
``v^* = [I - S G^T (G S G^T)^-1 G] v`` with the error covariance of eq. 26
``S (I - G^T (G S G^T)^-1 G S)``; :func:`interpolate` computes both for a
batch, using the band structure of ``G S G^T``.

*Filtering* (Problem 2, eq. 27-35) is the last block of the interpolation of
all the samples seen so far. :class:`EIVFilter` computes it recursively, as a
finite-memory update of the window ``x(t) = [y^(t-n+1..t), u^(t-n+1..t)]``:
with no prior on the new input, the only information a new pair ``u, y`` adds
about the past is the scalar innovation of eq. 34,

    eps(t+1) = y(t+1) - sum alpha_k y^*(t-n+k) - beta_{n+1} u(t+1) - sum beta_k u^*(t-n+k),

a linear function of the window's estimation error and of the new noise pair.
Conditioning the joint Gaussian of ``(x(t), y~(t+1), u~(t+1))`` on ``eps`` is
the gain of eq. 30 and 33, and the covariance update is the recursion of
eq. 35, written in the window's coordinates. The window covariance ``P(t)`` is
eq. 26 restricted to the last ``2n`` entries: its last diagonal entries are the
theoretical filtering error variances of ``u^(t)`` and ``y^(t)``.

Innovation-based checks (no truth needed): ``eps / sqrt(S)`` is white with unit
variance when the model and noise covariance are right, and because the
filtered residual ``u(t) - u^*(t)`` is the conditional mean of ``u~(t)``
(orthogonal to the error ``u^(t) - u^*(t)``),

    E[(u - u^*)^2] = sigma_u - var(u^ - u^*),

so ``sigma_u - mean((u - u^*)^2)`` is an empirical estimate of the filtering
error variance, to be compared with the mean of the theoretical ones.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import numpy as np

# scipy is imported inside the functions that use it: importing it costs
# ~75 MB of RSS, which a daemon whose sessions never call them need not pay.
from .._base import Config, Estimator
from .._errors import ConfigError
from .._validate import check_float, check_int
from ._interpolation import steady_interpolation_variances

#: Part III, Example 1: y(t+3) = 1.2 y(t+2) - 0.81 y(t+1) + 0.27 y(t) + 0.0885 u(t+3) + ...
EXAMPLE1 = {
    "alpha": [0.27, -0.81, 1.2],
    "beta": [0.0385, 0.0788, 0.168, 0.0885],
    "sigma_u": 0.25,
    "sigma_y": 0.64,
    "sigma_yu": 0.36,
}


#: the largest noise variance (and |covariance|) a config may give
MAX_VARIANCE = 1e100
#: the largest |alpha_i|, |beta_i|: the filter squares them with the variances
MAX_COEFFICIENT = 1e100


def _floats(param: str, value: Any, size: int | None = None) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ConfigError(param, f"must be a list of numbers, got {value!r}")
    out = tuple(check_float(param, v, lo=-MAX_COEFFICIENT, hi=MAX_COEFFICIENT) for v in value)
    if size is not None and len(out) != size:
        raise ConfigError(param, f"must have {size} entries, got {len(out)}")
    return out


@dataclasses.dataclass
class EIVFilterConfig(Config):
    alpha: Any = dataclasses.field(
        metadata={"doc": "alpha_1..alpha_n of eq. 18 (alpha_n multiplies y(t-1))"})
    beta: Any = dataclasses.field(
        metadata={"doc": "beta_1..beta_{n+1} of eq. 18 (beta_{n+1} multiplies u(t))"})
    sigma_u: float = dataclasses.field(metadata={"doc": "input noise variance"})
    sigma_y: float = dataclasses.field(metadata={"doc": "output noise variance"})
    sigma_yu: float = dataclasses.field(default=0.0, metadata={"doc": "noise covariance"})
    window: int = dataclasses.field(
        default=16, metadata={"doc": "how many recent filtered samples the estimate carries"})

    def validate(self) -> None:
        self.alpha = _floats("alpha", self.alpha)
        n = len(self.alpha)
        if not 1 <= n <= 32:
            raise ConfigError("alpha", f"model order n = len(alpha) must be 1..32, got {n}")
        self.beta = _floats("beta", self.beta, n + 1)
        # noise (co)variances beyond MAX_VARIANCE would overflow the filter's products
        # (variance times row square, innovation squares): refused, not an internal error
        self.sigma_u = check_float("sigma_u", self.sigma_u, lo=0.0, lo_open=True,
                                   hi=MAX_VARIANCE)
        self.sigma_y = check_float("sigma_y", self.sigma_y, lo=0.0, lo_open=True,
                                   hi=MAX_VARIANCE)
        self.sigma_yu = check_float("sigma_yu", self.sigma_yu, lo=-MAX_VARIANCE,
                                    hi=MAX_VARIANCE)
        if self.sigma_yu**2 >= self.sigma_u * self.sigma_y:
            raise ConfigError("sigma_yu", "noise covariance must be positive definite "
                                          "(sigma_yu^2 < sigma_u * sigma_y)")
        self.window = check_int("window", self.window, lo=1, hi=4096)


# ------------------------------------------------------------------ filtering
def _window_map(n: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Indices into ``(x(t), y~, u~)``, signs and index grid giving the next window."""
    idx = np.r_[1:n, 2 * n, n + 1:2 * n, 2 * n + 1]
    sgn = np.ones(2 * n)
    sgn[n - 1] = sgn[2 * n - 1] = -1.0
    return idx, sgn, np.ix_(idx, idx)


def _filter_step(xh: np.ndarray, p: np.ndarray, u: float, y: float, a: np.ndarray, b: float,
                 s2: np.ndarray, wmap: tuple[np.ndarray, np.ndarray, Any] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, float, float, float, float]:
    """One step of the finite-memory filter (eq. 30-35) in window coordinates.

    ``xh``, ``p``: window estimate ``[y^*(t-n+1..t), u^*(t-n+1..t)]`` and its error
    covariance. Returns the new window, its covariance, the innovation ``eps``
    (eq. 34), its variance ``S``, and the filtered residuals ``y - y^*``,
    ``u - u^*`` of the new sample.
    """
    n = xh.size // 2
    q = 2 * n + 2
    c = np.zeros((q, q))
    c[: 2 * n, : 2 * n] = p
    c[2 * n:, 2 * n:] = s2                                  # (y~, u~) of the new sample
    h = np.concatenate([a, [1.0, -b]])
    eps = y - float(a @ xh) - b * u
    ch = c @ h
    s = float(h @ ch)
    gain = ch / s
    z = np.concatenate([xh, [0.0, 0.0]]) + gain * eps
    c = c - np.outer(gain, ch)
    # new window: drop the oldest y^, u^; append y^ = y - y~, u^ = u - u~
    idx, sgn, grid = wmap if wmap is not None else _window_map(n)
    x_new = sgn * z[idx]
    x_new[n - 1] += y
    x_new[2 * n - 1] += u
    p_new = sgn[:, None] * c[grid] * sgn[None, :]
    p_new = 0.5 * (p_new + p_new.T)
    return x_new, p_new, eps, s, float(z[2 * n]), float(z[2 * n + 1])


_STATS = ("count", "nis_sum", "lag_sum", "lag_count", "ru2_sum", "ry2_sum", "vu_sum", "vy_sum")


class EIVFilter(Estimator):
    """Optimal EIV filtering of [u, y] for a known model and noise covariance."""

    kind: ClassVar[str] = "eiv-filter"
    preload = ("scipy.linalg",)
    ConfigClass: ClassVar[type[Config]] = EIVFilterConfig
    row_recursive: ClassVar[bool] = True
    columns: ClassVar[str] = "u, y"
    invalid_configs: ClassVar[list[tuple[dict[str, Any], str]]] = [
        ({"alpha": None}, "alpha"),
        ({"alpha": []}, "alpha"),
        ({"alpha": "0.5"}, "alpha"),
        ({"alpha": [0.5, float("nan"), 0.1]}, "alpha"),
        ({"beta": [0.1, 0.2]}, "beta"),
        ({"beta": None}, "beta"),
        ({"sigma_u": 0.0}, "sigma_u"),
        ({"sigma_y": -1.0}, "sigma_y"),
        ({"sigma_yu": 0.4}, "sigma_yu"),
        ({"sigma_yu": "x"}, "sigma_yu"),
        ({"window": 0}, "window"),
    ]

    config: EIVFilterConfig

    @property
    def width(self) -> int:
        return 2

    @property
    def _n(self) -> int:
        return len(self.config.alpha)

    def _noise(self) -> np.ndarray:
        c = self.config
        return np.array([[c.sigma_y, c.sigma_yu], [c.sigma_yu, c.sigma_u]])

    def _init_state(self) -> None:
        n = self._n
        self._x = np.zeros(2 * n)
        self._p = np.zeros((2 * n, 2 * n))
        self._recent = np.zeros((0, 4))          # u_hat, y_hat, var_u, var_y
        self._last = np.zeros(3)                  # eps, S, previous normalized innovation
        self._stats = np.zeros(len(_STATS))
        self._interp: tuple[float, float] | None = None

    def _update(self, x: np.ndarray) -> None:
        n = self._n
        cfg = self.config
        a = np.concatenate([np.asarray(cfg.alpha), np.asarray(cfg.beta)[:-1]])
        b = float(cfg.beta[-1])
        s2 = self._noise()
        xh, p = self._x.copy(), self._p.copy()
        last = self._last.copy()
        st = dict(zip(_STATS, self._stats.tolist(), strict=True))
        recent = [tuple(r) for r in self._recent]
        wmap = _window_map(n)
        t = self.samples
        for u, y in x:
            u, y = float(u), float(y)
            if t < n:
                # no relation involves these samples yet: the ML estimate is the data
                xh[t], xh[n + t] = y, u
                p[t, t], p[n + t, n + t], p[t, n + t], p[n + t, t] = (
                    cfg.sigma_y, cfg.sigma_u, cfg.sigma_yu, cfg.sigma_yu)
                ry = ru = 0.0
            else:
                xh, p, eps, s, ry, ru = _filter_step(xh, p, u, y, a, b, s2, wmap)
                nu = eps / math.sqrt(s)
                st["nis_sum"] += nu * nu
                if t > n:
                    st["lag_sum"] += nu * last[2]
                    st["lag_count"] += 1.0
                last = np.array([eps, s, nu])
            t += 1
            k = min(t, n) - 1
            vu, vy = float(p[n + k, n + k]), float(p[k, k])
            st["count"] += 1.0
            st["ru2_sum"] += ru * ru
            st["ry2_sum"] += ry * ry
            st["vu_sum"] += vu
            st["vy_sum"] += vy
            recent.append((u - ru, y - ry, vu, vy))
        recent = recent[-int(cfg.window):]
        self._x, self._p, self._last = xh, p, last
        self._stats = np.array([st[k] for k in _STATS])
        self._recent = np.array(recent, dtype=float).reshape(-1, 4)

    def _get_state(self) -> dict[str, Any]:
        return {"x": self._x.copy(), "p": self._p.copy(), "recent": self._recent.copy(),
                "last": self._last.copy(), "stats": self._stats.copy()}

    def _set_state(self, data: dict[str, Any]) -> None:
        n = self._n
        x = np.array(data["x"], dtype=np.float64)
        p = np.array(data["p"], dtype=np.float64)
        recent = np.array(data["recent"], dtype=np.float64).reshape(-1, 4)
        if x.shape != (2 * n,) or p.shape != (2 * n, 2 * n):
            raise ConfigError("state", "state arrays do not match the config")
        self._x, self._p, self._recent = x, p, recent
        self._last = np.array(data["last"], dtype=np.float64)
        self._stats = np.array(data["stats"], dtype=np.float64)

    def _interpolation_variances(self) -> tuple[float, float]:
        if self._interp is None:
            c = self.config
            self._interp = steady_interpolation_variances(c.alpha, c.beta, c.sigma_u, c.sigma_y,
                                                          c.sigma_yu)
        return self._interp

    def _estimate(self) -> dict[str, Any]:
        n = self._n
        iu, iy = self._interpolation_variances()
        base: dict[str, Any] = {"interp_var_u": iu, "interp_var_y": iy}
        if self.samples <= n:
            return {**base, "ready": False,
                    "reason": f"need more than n = {n} samples before the model relates them"}
        st = dict(zip(_STATS, self._stats.tolist(), strict=True))
        m = st["count"]
        innov = m - n
        recent = self._recent
        flags: list[str] = []
        nis = st["nis_sum"] / innov
        lag = st["lag_sum"] / st["lag_count"] if st["lag_count"] else 0.0
        if innov >= 30:
            z = (nis - 1.0) / math.sqrt(2.0 / innov)
            if z > 4.0:
                flags.append("innovations_too_large")
            elif z < -4.0:
                flags.append("innovations_too_small")
            if st["lag_count"] >= 30 and abs(lag) * math.sqrt(st["lag_count"]) > 4.0:
                flags.append("innovations_correlated")
        return {
            **base,
            "ready": True,
            "u_hat": float(recent[-1, 0]),
            "y_hat": float(recent[-1, 1]),
            "var_u": float(recent[-1, 2]),
            "var_y": float(recent[-1, 3]),
            "u_hat_recent": recent[:, 0],
            "y_hat_recent": recent[:, 1],
            "innovation": float(self._last[0]),
            "innovation_var": float(self._last[1]),
            "nis": nis,
            "innovation_lag1": lag,
            "var_u_empirical": self.config.sigma_u - st["ru2_sum"] / m,
            "var_y_empirical": self.config.sigma_y - st["ry2_sum"] / m,
            "var_u_theory_mean": st["vu_sum"] / m,
            "var_y_theory_mean": st["vy_sum"] / m,
            "flags": flags,
        }

    @classmethod
    def example_config(cls) -> dict[str, Any]:
        return {**EXAMPLE1, "window": 8}

    @classmethod
    def simulate(cls, config: dict[str, Any], n_rows: int, rng: np.random.Generator) -> np.ndarray:
        """Rows ``[u, y]`` of the model with the configured noise.

        The noise-free input is a unit-variance AR(1) sequence whose pole is chosen,
        when possible, so that the noise-free output has unit variance too (as in
        Part III, Example 1); otherwise it is white.
        """
        cfg = EIVFilterConfig.from_dict(config)
        u_hat, y_hat = simulate_noise_free(cfg.alpha, cfg.beta, n_rows, rng)
        s2 = np.array([[cfg.sigma_u, cfg.sigma_yu], [cfg.sigma_yu, cfg.sigma_y]])
        noise = rng.standard_normal((n_rows, 2)) @ np.linalg.cholesky(s2).T
        return np.column_stack([u_hat, y_hat]) + noise


def _output_variance(alpha: np.ndarray, beta: np.ndarray, rho: float) -> float:
    """var(y^) / var(u^) for a unit-variance AR(1) input with pole ``rho``."""
    from scipy.signal import lfilter
    imp = np.zeros(3000)
    imp[0] = math.sqrt(1.0 - rho * rho)
    g = lfilter([1.0], [1.0, -rho], imp)
    h = lfilter(beta[::-1], np.concatenate([[1.0], -alpha[::-1]]), g)
    return float(h @ h)


def simulate_noise_free(alpha: Any, beta: Any, n_rows: int, rng: np.random.Generator,
                        burn: int = 500) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free ``u^``, ``y^`` of eq. 18 (input as described in :meth:`EIVFilter.simulate`)."""
    from scipy.optimize import brentq
    from scipy.signal import lfilter
    alpha = np.asarray(alpha, dtype=float)
    beta = np.asarray(beta, dtype=float)
    rho = 0.0
    lo, hi = _output_variance(alpha, beta, 0.0) - 1.0, _output_variance(alpha, beta, 0.95) - 1.0
    if np.isfinite(lo) and np.isfinite(hi) and lo * hi < 0:
        rho = brentq(lambda r: _output_variance(alpha, beta, r) - 1.0, 0.0, 0.95)
    e = rng.standard_normal(n_rows + burn) * math.sqrt(1.0 - rho * rho)
    u = lfilter([1.0], [1.0, -rho], e)
    y = lfilter(beta[::-1], np.concatenate([[1.0], -alpha[::-1]]), u)
    return u[burn:], y[burn:]
