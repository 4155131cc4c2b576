"""Blind identification of a two-channel FIR system from its noisy outputs only.

Guidorzi, Diversi and Soverini, "Some issues on errors-in-variables
identification", Part III, "Blind identification of SIMO FIR systems", eq. 1-11
(after Diversi, Guidorzi and Soverini 2005a). Two channels of order ``n``
driven by the same unknown input (eq. 1-3)::

    y_i(t) = sum_{k=0..n} h_i(k) u(t - k) + w_i(t),   i = 1, 2,

with white noises ``w_1``, ``w_2`` of different (unbalanced) variances. The
cross relation ``H_2 y^_1 = H_1 y^_2`` (eq. 4) makes the covariance of the
noise-free regressor ``[y^_1(t-n) .. y^_1(t), y^_2(t-n) .. y^_2(t)]`` singular,
with kernel (eq. 5-9)::

    h = [h_2(n) .. h_2(0), -h_1(n) .. -h_1(0)]^T,

and the noisy covariance is ``Sigma_n = Sigma^_n + diag[s_1 I_{n+1}, s_2 I_{n+1}]``
(eq. 10-11): a dynamic Frisch problem with a two-dimensional noise space.

The point of the singularity curve ``S(Sigma_n)`` is chosen with the shifted
relation criterion of Part II (eq. 13-19, Beghelli et al. 1993, Diversi et al.
2004) transposed to this problem: at the true noise point, the order ``n + 1``
matrix ``Sigma^_{n+1}`` has the two-dimensional kernel spanned by ``h`` padded
with a zero at either end of each channel block (``v'``, ``v''``, eq. 14-15).
For a direction of the noise plane, ``P'`` and ``P''`` are its intersections
with ``S(Sigma_n)`` and ``S(Sigma_{n+1})`` (eq. 16), ``h(P')`` spans
``ker(Sigma_n - Sigma~(P'))`` and (eq. 17)::

    J = trace([v' v'']^T (Sigma_{n+1} - Sigma~(P'')) [v' v''])  >= 0,

zero only at the true point (eq. 18-19). ``J`` is minimized over the direction
angle (grid, then bounded Brent search). The channels are identifiable up to a
common scale only if ``H_1`` and ``H_2`` have no common zero.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np

# scipy is imported inside the functions that use it: importing it costs
# ~75 MB of RSS, which a daemon whose sessions never call them need not pay.
from .._base import Config, Estimator
from .._errors import ConfigError
from .._validate import check_int
from ._lagcov import accumulate_outer, lagged_regressors

#: channels used by :meth:`BlindFIR.simulate` for n = 2 (no common zero)
EXAMPLE_H1 = np.array([1.0, -0.6, 0.25])
EXAMPLE_H2 = np.array([0.4, 1.0, 0.5])


@dataclasses.dataclass
class BlindFIRConfig(Config):
    n: int = dataclasses.field(default=2, metadata={"doc": "channel order n (eq. 2)"})

    def validate(self) -> None:
        self.n = check_int("n", self.n, lo=1, hi=32)


def normalize_channels(h1: np.ndarray, h2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale so that ``||[h1, h2]|| = 1`` and the largest-magnitude entry is positive."""
    h = np.concatenate([h1, h2])
    h = h / np.linalg.norm(h)
    if h[np.argmax(np.abs(h))] < 0:
        h = -h
    return h[: h1.size].copy(), h[h1.size:].copy()


def channel_error(h1: np.ndarray, h2: np.ndarray, g1: np.ndarray, g2: np.ndarray) -> float:
    """Normalized channel error ``min_sign ||g/||g|| -+ h/||h|| ||``."""
    h = np.concatenate([h1, h2])
    g = np.concatenate([g1, g2])
    h = h / np.linalg.norm(h)
    g = g / np.linalg.norm(g)
    return float(min(np.linalg.norm(h - g), np.linalg.norm(h + g)))


def _block_diag_noise(k: int, s1: float, s2: float) -> np.ndarray:
    return np.concatenate([np.full(k + 1, s1), np.full(k + 1, s2)])


def _surface(sigma: np.ndarray, k: int, d: np.ndarray) -> tuple[float, np.ndarray]:
    """Intersection ``lambda d`` of direction ``d`` with ``S(Sigma_k)`` and the kernel vector.

    ``lambda = 1 / lambda_max(D^1/2 Sigma^-1 D^1/2)``; the kernel of
    ``Sigma - lambda D`` is ``Sigma^-1 D^1/2 z`` for the top eigenvector ``z``.
    """
    root = np.sqrt(_block_diag_noise(k, d[0], d[1]))
    inv = np.linalg.inv(sigma)
    m = root[:, None] * inv * root[None, :]
    w, z = np.linalg.eigh(0.5 * (m + m.T))
    theta = inv @ (root * z[:, -1])
    return float(1.0 / w[-1]), theta / np.linalg.norm(theta)


def _cost(sig_n: np.ndarray, sig_n1: np.ndarray, n: int, psi: float
          ) -> tuple[float, float, np.ndarray, float]:
    """Shifted relation cost J (Part II eq. 17) along the direction angle ``psi``."""
    d = np.array([np.cos(psi) ** 2, np.sin(psi) ** 2])
    lam_n, theta = _surface(sig_n, n, d)
    lam_n1, _ = _surface(sig_n1, n + 1, d)
    t1, t2 = theta[: n + 1], theta[n + 1:]
    z = np.zeros(1)
    v1 = np.concatenate([z, t1, z, t2])
    v2 = np.concatenate([t1, z, t2, z])
    v = np.column_stack([v1, v2])
    hat = sig_n1 - np.diag(_block_diag_noise(n + 1, lam_n1 * d[0], lam_n1 * d[1]))
    return float(np.trace(v.T @ hat @ v)), lam_n, theta, lam_n1


def solve(sig_n1: np.ndarray, n: int) -> dict[str, Any]:
    """Blind two-channel FIR estimate from the covariance of the order ``n + 1`` regressor.

    ``sig_n1`` is the ``2(n+2)`` square covariance of
    ``[y_1(t-n-1) .. y_1(t), y_2(t-n-1) .. y_2(t)]``; ``Sigma_n`` is its
    sub-matrix for lags ``t-n .. t``. Returns ``h1``, ``h2``, ``sigma_1``,
    ``sigma_2``, ``cost`` and ``flags`` (or ``ready: False``).
    """
    from scipy.optimize import minimize_scalar
    p = n + 2
    keep = np.r_[1:p, p + 1:2 * p]
    sig_n = sig_n1[np.ix_(keep, keep)]
    ev = np.linalg.eigvalsh(sig_n1)
    if not ev[0] > 1e-12 * max(ev[-1], 1e-300):
        return {"ready": False,
                "reason": "covariance of the order n+1 regressor is not positive definite"}
    grid = np.linspace(0.0, 0.5 * np.pi, 91)
    costs = np.array([_cost(sig_n, sig_n1, n, float(g))[0] for g in grid])
    i = int(np.argmin(costs))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    fit = minimize_scalar(lambda g: _cost(sig_n, sig_n1, n, g)[0], bounds=(lo, hi),
                          method="bounded", options={"xatol": 1e-12})
    psi = float(fit.x) if fit.fun <= costs[i] else float(grid[i])
    j, lam_n, theta, lam_n1 = _cost(sig_n, sig_n1, n, psi)
    h2 = theta[: n + 1][::-1]
    h1 = -theta[n + 1:][::-1]
    h1, h2 = normalize_channels(h1, h2)
    d = np.array([np.cos(psi) ** 2, np.sin(psi) ** 2])
    flags: list[str] = []
    if d.min() < 1e-10:
        flags.append("noise_free_channel")
    scale = float(np.trace(sig_n1)) / sig_n1.shape[0]
    return {
        "ready": True,
        "h1": h1,
        "h2": h2,
        "sigma_1": lam_n * d[0],
        "sigma_2": lam_n * d[1],
        "sigma_1_shifted": lam_n1 * d[0],
        "sigma_2_shifted": lam_n1 * d[1],
        "cost": j / scale,
        "flags": flags,
    }


class BlindFIR(Estimator):
    """Blind two-channel FIR identification in unbalanced noise (Frisch scheme)."""

    kind: ClassVar[str] = "blind-fir"
    preload = ("scipy.optimize",)
    ConfigClass: ClassVar[type[Config]] = BlindFIRConfig
    row_recursive: ClassVar[bool] = True
    columns: ClassVar[str] = "y1, y2"
    invalid_configs: ClassVar[list[tuple[dict[str, Any], str]]] = [
        ({"n": 0}, "n"),
        ({"n": 1.5}, "n"),
        ({"n": "3"}, "n"),
        ({"n": 33}, "n"),
    ]

    config: BlindFIRConfig

    @property
    def width(self) -> int:
        return 2

    def _init_state(self) -> None:
        p = 2 * (int(self.config.n) + 2)
        self._s = np.zeros((p, p))
        self._tail = np.zeros((0, 2))
        self._m = 0
        self._cache: tuple[int, dict[str, Any]] | None = None

    def _update(self, x: np.ndarray) -> None:
        phi, tail = lagged_regressors(self._tail, x, int(self.config.n) + 1)
        s = accumulate_outer(self._s, phi)
        self._s, self._tail, self._m = s, tail, self._m + phi.shape[0]
        self._cache = None

    def _get_state(self) -> dict[str, Any]:
        return {"s": self._s.copy(), "tail": self._tail.copy(), "m": int(self._m)}

    def _set_state(self, data: dict[str, Any]) -> None:
        p = 2 * (int(self.config.n) + 2)
        s = np.array(data["s"], dtype=np.float64)
        tail = np.array(data["tail"], dtype=np.float64).reshape(-1, 2)
        if s.shape != (p, p) or tail.shape[0] > int(self.config.n) + 1:
            raise ConfigError("state", "state arrays do not match the config")
        self._s, self._tail, self._m = s, tail, int(data["m"])
        self._cache = None

    def _estimate(self) -> dict[str, Any]:
        if self._cache is not None and self._cache[0] == self.samples:
            return dict(self._cache[1])
        n = int(self.config.n)
        base: dict[str, Any] = {"regressors": int(self._m)}
        need = 4 * (n + 2)
        if self._m < need:
            out = {**base, "ready": False,
                   "reason": f"need at least {need} complete regressors of n + 2 lags, "
                             f"have {self._m}"}
        else:
            r = self._s / self._m
            out = {**base, **solve(0.5 * (r + r.T), n)}
        self._cache = (self.samples, out)
        return dict(out)

    @classmethod
    def example_config(cls) -> dict[str, Any]:
        return {"n": 2}

    @classmethod
    def simulate(cls, config: dict[str, Any], n_rows: int, rng: np.random.Generator) -> np.ndarray:
        """White unit input through two channels; noise at 10 % and 30 % of the output power.

        ``n = 2`` uses :data:`EXAMPLE_H1`, :data:`EXAMPLE_H2`; other orders draw
        fixed pseudo-random channels (seed 7).
        """
        n = int(BlindFIRConfig.from_dict(config).n)
        if n == 2:
            h1, h2 = EXAMPLE_H1, EXAMPLE_H2
        else:
            g = np.random.default_rng(7).standard_normal((2, n + 1))
            h1, h2 = g[0], g[1]
        return simulate_channels(h1, h2, 0.1 * float(h1 @ h1), 0.3 * float(h2 @ h2),
                                 n_rows, rng)


def simulate_channels(h1: np.ndarray, h2: np.ndarray, s1: float, s2: float, n_rows: int,
                      rng: np.random.Generator) -> np.ndarray:
    """Rows ``[y1, y2]`` (eq. 1-3) for a white unit-variance input; ``s1``, ``s2`` variances."""
    from scipy.signal import lfilter
    burn = max(h1.size, h2.size)
    u = rng.standard_normal(n_rows + burn)
    y1 = lfilter(h1, [1.0], u)[burn:] + rng.standard_normal(n_rows) * np.sqrt(s1)
    y2 = lfilter(h2, [1.0], u)[burn:] + rng.standard_normal(n_rows) * np.sqrt(s2)
    return np.column_stack([y1, y2])
