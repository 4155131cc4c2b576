"""AR(n) process observed in additive white noise, identified in the Frisch scheme.

Guidorzi, Diversi and Soverini, "Some issues on errors-in-variables
identification", Part III, "Identification of noisy autoregressive models"
(after Diversi, Soverini and Guidorzi 2005 and Diversi, Guidorzi and Soverini
2005d). Model (eq. 12-13)::

    x(t) = alpha_1 x(t-1) + ... + alpha_n x(t-n) + e(t)
    y(t) = x(t) + w(t)

with ``e`` and ``w`` zero-mean, white and mutually uncorrelated.

With ``phi_y(t) = [y(t-n) ... y(t)]^T`` and ``theta = [alpha_n ... alpha_1 -1]^T``
the covariance ``Sigma_n = E[phi_y phi_y^T]`` satisfies (eq. 16-17)::

    (Sigma_n - diag[sigma_w^2 I_n, sigma_w^2 + sigma_e^2]) theta = 0.

For every ``sigma_w^2`` in ``[0, lambda_min(Sigma_n))`` there is exactly one
``sigma_e^2`` making that matrix singular (positive semidefinite with a
one-dimensional kernel): the admissible points form a one-parameter family. With
``A = Sigma_n - sigma_w^2 I`` and ``e_last`` the last unit vector,

    sigma_e^2(sigma_w^2) = 1 / (e_last^T A^-1 e_last),
    theta(sigma_w^2)     = -A^-1 e_last / (e_last^T A^-1 e_last)

(a Schur complement). ``sigma_w^2 = 0`` gives the ordinary Yule-Walker
estimate. The point of the family is chosen with equations that the additive
noise does not touch: the high-order Yule-Walker equations (the AR analogue of
Part II eq. 30-37)::

    E[y(t-n-j) phi_y(t)^T] theta = 0,   j = 1..q,

which involve the autocorrelations at lags 1..n+q only. The estimate minimizes
``J(sigma_w^2) = || Sigma^h theta(sigma_w^2) ||^2`` (Part II eq. 37) over the
family; the minimum is located by the sign changes of ``dJ/dsigma_w^2`` on a
grid and polished with Brent's root finder on the analytic derivative.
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


@dataclasses.dataclass
class NoisyARConfig(Config):
    n: int = dataclasses.field(default=2, metadata={"doc": "AR order n (eq. 12)"})
    q: int | None = dataclasses.field(
        default=None,
        metadata={"doc": "number of high-order Yule-Walker equations (lags n+1..n+q); "
                         "default n"},
    )

    def validate(self) -> None:
        self.n = check_int("n", self.n, lo=1, hi=64)
        if self.q is None:
            self.q = self.n
        self.q = check_int("q", self.q, lo=1, hi=256)


def default_alpha(n: int) -> np.ndarray:
    """A stable AR(n) (slides' sign convention) used by :meth:`NoisyAR.simulate`.

    Poles in complex pairs of radius 0.85 at angles pi (2k + 1) / (n + 1), and
    a real pole at 0.6 when ``n`` is odd.
    """
    poles: list[complex] = []
    pairs = n // 2
    for k in range(pairs):
        ang = np.pi * (2 * k + 1) / (2 * pairs + 1)
        poles += [0.85 * np.exp(1j * ang), 0.85 * np.exp(-1j * ang)]
    if n % 2:
        poles.append(0.6)
    den = np.real(np.poly(poles))            # 1, -alpha_1, ..., -alpha_n
    return -den[1:]


def simulate_ar(alpha: np.ndarray, sigma_e: float, sigma_w: float, n_rows: int,
                rng: np.random.Generator, burn: int = 500) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free ``x`` and noisy ``y`` (eq. 12-13); ``sigma_e``, ``sigma_w`` are variances."""
    from scipy.signal import lfilter
    alpha = np.asarray(alpha, dtype=float)
    e = rng.standard_normal(n_rows + burn) * np.sqrt(sigma_e)
    x = lfilter([1.0], np.concatenate([[1.0], -alpha]), e)[burn:]
    y = x + rng.standard_normal(n_rows) * np.sqrt(sigma_w)
    return x, y


def ar_variance(alpha: np.ndarray, sigma_e: float) -> float:
    """Stationary variance r_x(0) of the AR process (from its impulse response)."""
    from scipy.signal import lfilter
    alpha = np.asarray(alpha, dtype=float)
    imp = np.zeros(4000)
    imp[0] = 1.0
    h = lfilter([1.0], np.concatenate([[1.0], -alpha]), imp)
    return float(sigma_e * np.sum(h * h))


class _Family:
    """The one-parameter family theta(s), s = sigma_w^2, and the cost J(s) (eq. 37)."""

    def __init__(self, sigma_n: np.ndarray, sigma_h: np.ndarray) -> None:
        lam, v = np.linalg.eigh(sigma_n)
        self.lam = lam
        self.v = v
        self.w = v[-1, :].copy()               # V^T e_last
        self.k = sigma_h @ v                   # Sigma^h V

    def _parts(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        d = self.lam[None, :] - s[:, None]     # (G, n+1), positive on the admissible range
        g = self.w[None, :] / d
        g2 = g / d
        c = np.sum(self.w[None, :] * g, axis=1)
        c2 = np.sum(self.w[None, :] * g2, axis=1)
        return g, g2, c, c2

    def cost(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """J(s) and dJ/ds for an array of s."""
        g, g2, c, c2 = self._parts(s)
        kg = g @ self.k.T                      # (G, q)
        r = kg / c[:, None]
        dr = (g2 @ self.k.T) / c[:, None] - kg * (c2 / c**2)[:, None]
        return np.sum(r * r, axis=1), 2.0 * np.sum(r * dr, axis=1)

    def theta(self, s: float) -> tuple[np.ndarray, float]:
        """theta(s) = [alpha_n .. alpha_1, -1] and sigma_e^2(s)."""
        g, _, c, _ = self._parts(np.array([s]))
        b = self.v @ g[0]
        return -b / c[0], float(1.0 / c[0])


def _minimize(fam: _Family, lam_min: float, flags: list[str]) -> tuple[float, float]:
    """Global minimum of J on [0, lambda_min): grid, then roots of dJ/ds."""
    from scipy.optimize import brentq
    frac = np.unique(np.concatenate([
        np.linspace(0.0, 1.0, 257)[:-1],
        1.0 - np.logspace(-12, -2.4, 40),
    ]))
    grid = lam_min * frac
    j, dj = fam.cost(grid)
    cands: list[float] = []
    if dj[0] >= 0.0:
        cands.append(0.0)
    for i in np.nonzero((dj[:-1] < 0.0) & (dj[1:] >= 0.0))[0]:
        a, b = float(grid[i]), float(grid[i + 1])

        def dfun(s: float) -> float:
            return float(fam.cost(np.array([s]))[1][0])

        cands.append(brentq(dfun, a, b, xtol=1e-300, rtol=4 * np.finfo(float).eps,
                            maxiter=200))
    at_bound = bool(dj[-1] < 0.0)
    if at_bound:
        cands.append(float(grid[-1]))
    cj = fam.cost(np.array(cands))[0]
    best = int(np.argmin(cj))
    s = float(cands[best])
    if s == 0.0:
        flags.append("sigma_w_at_zero")
    if at_bound and best == len(cands) - 1:
        flags.append("sigma_w_at_bound")
    return s, float(cj[best])


def solve(r: np.ndarray, n: int, q: int) -> dict[str, Any]:
    """Frisch solution of the noisy AR(n) problem from a covariance of ``[y(t-n-q) .. y(t)]``.

    ``r`` is the ``(n+q+1) x (n+q+1)`` (sample or exact) covariance of the
    regressor; its lower-right ``(n+1)`` block is ``Sigma_n`` (eq. 17) and its
    first ``q`` rows restricted to the last ``n+1`` columns are the high-order
    Yule-Walker matrix ``Sigma^h``. Returns the estimate keys of ``noisy-ar``
    (``ready``, ``alpha``, ``sigma_e``, ``sigma_w``, ...) or ``ready: False``.
    """
    sigma_n = r[q:, q:]
    sigma_h = r[:q, q:]
    fam = _Family(sigma_n, sigma_h)
    lam_min = float(fam.lam[0])
    if not lam_min > 1e-12 * max(float(fam.lam[-1]), 1e-300):
        return {"ready": False,
                "reason": "sample covariance of [y(t-n) .. y(t)] is not positive definite"}
    flags: list[str] = []
    s_opt, j_opt = _minimize(fam, lam_min, flags)
    theta, sig_e = fam.theta(s_opt)
    alpha = -theta[:-1][::-1] / theta[-1]
    theta_yw, sig_e_yw = fam.theta(0.0)
    alpha_yw = -theta_yw[:-1][::-1] / theta_yw[-1]
    roots = np.roots(np.concatenate([[1.0], -alpha]))
    stable = bool(np.all(np.abs(roots) < 1.0))
    if not stable:
        flags.append("unstable")
    return {
        "ready": True,
        "alpha": alpha,
        "sigma_e": sig_e,
        "sigma_w": s_opt,
        "sigma_x": float(sigma_n[-1, -1] - s_opt),
        "sigma_w_max": lam_min,
        "cost": j_opt,
        "stable": stable,
        "alpha_yw": alpha_yw,
        "sigma_e_yw": sig_e_yw,
        "flags": flags,
    }


class NoisyAR(Estimator):
    """Noisy AR(n): Frisch family of singular covariances + high-order Yule-Walker choice."""

    kind: ClassVar[str] = "noisy-ar"
    #: the order search multiplies lag covariances (squares of y) together in its
    #: determinants and polynomial roots: products of two stay below 1e300
    max_abs: ClassVar[float] = 1e75
    preload = ("scipy.optimize",)
    ConfigClass: ClassVar[type[Config]] = NoisyARConfig
    row_recursive: ClassVar[bool] = True
    columns: ClassVar[str] = "y"
    invalid_configs: ClassVar[list[tuple[dict[str, Any], str]]] = [
        ({"n": 0}, "n"),
        ({"n": 2.5}, "n"),
        ({"n": "2"}, "n"),
        ({"q": 0}, "q"),
        ({"q": True}, "q"),
    ]

    config: NoisyARConfig

    # ---------------------------------------------------------------- protocol
    @property
    def width(self) -> int:
        return 1

    @property
    def _lags(self) -> int:
        return int(self.config.n) + int(self.config.q or 0)

    def _init_state(self) -> None:
        p = self._lags + 1
        self._s = np.zeros((p, p))
        self._tail = np.zeros((0, 1))
        self._m = 0
        self._cache: tuple[int, dict[str, Any]] | None = None

    def _update(self, x: np.ndarray) -> None:
        phi, tail = lagged_regressors(self._tail, x, self._lags)
        s = accumulate_outer(self._s, phi)
        self._s, self._tail, self._m = s, tail, self._m + phi.shape[0]
        self._cache = None

    def _get_state(self) -> dict[str, Any]:
        return {"s": self._s.copy(), "tail": self._tail.copy(), "m": int(self._m)}

    def _set_state(self, data: dict[str, Any]) -> None:
        p = self._lags + 1
        s = np.array(data["s"], dtype=np.float64)
        tail = np.array(data["tail"], dtype=np.float64).reshape(-1, 1)
        if s.shape != (p, p) or tail.shape[0] > self._lags:
            raise ConfigError("state", "state arrays do not match the config")
        self._s, self._tail, self._m = s, tail, int(data["m"])
        self._cache = None

    # --------------------------------------------------------------- estimate
    def _estimate(self) -> dict[str, Any]:
        if self._cache is not None and self._cache[0] == self.samples:
            return dict(self._cache[1])
        out = self._compute()
        self._cache = (self.samples, out)
        return dict(out)

    def _compute(self) -> dict[str, Any]:
        n, q = int(self.config.n), int(self.config.q or 0)
        base: dict[str, Any] = {"regressors": int(self._m)}
        need = self._lags + n + 2
        if self._m < need:
            return {**base, "ready": False,
                    "reason": f"need at least {need} complete regressors of {self._lags + 1} "
                              f"lags (n + q + 1), have {self._m}"}
        r = self._s / self._m
        return {**base, **solve(0.5 * (r + r.T), n, q)}

    # ------------------------------------------------------------- simulation
    @classmethod
    def example_config(cls) -> dict[str, Any]:
        return {"n": 2, "q": 2}

    @classmethod
    def simulate(cls, config: dict[str, Any], n_rows: int, rng: np.random.Generator) -> np.ndarray:
        """Rows from :func:`default_alpha`, ``sigma_e^2 = 1`` and 0 dB SNR."""
        cfg = NoisyARConfig.from_dict(config)
        alpha = default_alpha(int(cfg.n))
        _, y = simulate_ar(alpha, 1.0, ar_variance(alpha, 1.0), n_rows, rng)
        return y[:, None]
