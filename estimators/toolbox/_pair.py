"""Criterion 1: the Frisch solution from two independent covariance matrices.

Guidorzi, Diversi and Soverini, "Some issues on errors-in-variables
identification", Part I, Definition 4 and Theorems 9-10 (after Guidorzi 1991),
Criterion 1 and Remarks 2-4 (after Guidorzi and Diversi 2006).

Two experiments on the same static process ``a_1 x_1 + ... + a_n x_n = 0``
(Part I eq. 2a) with the same diagonal Frisch noise ``Sigma~`` (eq. 20) give
two noisy covariance matrices ``Sigma_1``, ``Sigma_2`` (eq. 5). Each has a
singularity hypersurface ``S(Sigma_i)`` in the noise space (Theorem 1,
Definition 2); a point ``P`` of it defines ``a(P)`` by ``(Sigma_i - diag P) a = 0``
(eq. 27). Theorem 10: exactly one common point is mapped by both matrices into
the same ``a``. Criterion 1 takes the point minimizing ``f = ||a' - a''||_2``
(Remark 2), serves ``a'``, ``a''``, their mean (Remark 3) and ``f`` as the
reliability measure.

With finite data the two surfaces often do not intersect where they should
(Remark 4), so this implementation parametrizes both surfaces by the
*directions* of the noise space (the Guidorzi-Pierantoni idea recalled in
Part II, "Multivariable Frisch identification"): a direction ``d >= 0`` meets
``S(Sigma_i)`` at ``P_i = lambda_i d`` with

    lambda_i = 1 / lambda_max(D^1/2 Sigma_i^-1 D^1/2),    D = diag(d),

and ``a_i(d)`` spans ``ker(Sigma_i - lambda_i D)``. The estimate minimizes
``||a'(d) - a''(d)||`` over directions (Gauss-Newton / Levenberg-Marquardt on
the ``n - 1`` components that remain once the last coefficient is normalized
to 1, MINPACK's Levenberg-Marquardt from the best few directions of a lattice
on the simplex of directions). When the matrices are independent and
noise-free up to a common diagonal noise, the minimum is zero, the two points
coincide and ``a`` is exact (Theorem 9, Corollary 1). The points of both
surfaces along the chosen direction are served as noise estimates.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any, ClassVar

import numpy as np

# scipy is imported inside the functions that use it: importing it costs
# ~75 MB of RSS, which a daemon whose sessions never call them need not pay.
from .._base import Config, Estimator
from .._errors import ConfigError, RowsError
from .._validate import check_int
from ._lagcov import accumulate_outer

#: the noise-free covariance matrices of Part I, "A numerical example"
TABLE1_SIGMA1 = np.array([[3.0, 12.0, -12.0], [12.0, 56.0, -52.0], [-12.0, -52.0, 50.0]])
TABLE1_SIGMA2 = np.array([[14.0, 18.0, -37.0], [18.0, 36.0, -54.0], [-37.0, -54.0, 101.0]])
TABLE1_A = np.array([2.0, 0.5, 1.0])


@dataclasses.dataclass
class PairConfig(Config):
    n: int = dataclasses.field(default=3, metadata={"doc": "number of variables x1..xn"})

    def validate(self) -> None:
        self.n = check_int("n", self.n, lo=2, hi=32)


def _root_direction(phi: np.ndarray) -> np.ndarray:
    """Hyperspherical coordinates: a unit vector ``u``; the direction is ``d = u * u``.

    Working with ``u`` (signs allowed) instead of ``sqrt(d)`` keeps the residuals
    smooth where a noise variance is zero (a face of the orthant).
    """
    n = phi.size + 1
    u = np.empty(n)
    s = 1.0
    for i, p in enumerate(phi):
        u[i] = s * np.cos(p)
        s *= np.sin(p)
    u[-1] = s
    return u


def _angles(d: np.ndarray) -> np.ndarray:
    """Angles whose :func:`_root_direction` squares to the direction ``d > 0``."""
    u = np.sqrt(d / d.sum())
    phi = np.empty(d.size - 1)
    s = 1.0
    for i in range(d.size - 1):
        phi[i] = np.arccos(np.clip(u[i] / s, -1.0, 1.0)) if s > 0 else 0.0
        s *= np.sin(phi[i])
    return phi


def surface_point(linv: np.ndarray, u: np.ndarray) -> tuple[float, np.ndarray]:
    """Where direction ``d = u * u`` meets ``S(Sigma)``, and the kernel vector there.

    ``linv`` is ``L^-1`` for the lower Cholesky factor ``L`` of ``Sigma``. With
    ``M = L^-1 diag(u)`` (``diag(u) diag(u) = D``) and its largest singular value
    ``s`` (left vector ``p``), ``lambda = 1 / s^2`` and ``a = L^-T p`` satisfies
    ``(Sigma - lambda D) a = 0``. Returns ``(lambda, a)`` with ``a`` of unit norm.
    """
    uu, sv, _ = np.linalg.svd(linv * u[None, :])
    a = linv.T @ uu[:, 0]
    return float(1.0 / sv[0] ** 2), a / np.linalg.norm(a)


def _kernels(linv: np.ndarray, u: np.ndarray) -> np.ndarray:
    """:func:`surface_point` kernel vectors for a stack of ``u`` (rows), last entry 1."""
    uu = np.linalg.svd(linv[None, :, :] * u[:, None, :])[0]
    a = uu[:, :, 0] @ linv
    last = a[:, -1:]
    return a / np.where(np.abs(last) < 1e-12, 1e-12, last)


_N_POLISH = 2


def _start_directions(n: int) -> list[np.ndarray]:
    """Starting directions: a lattice on the simplex (small ``n``) or ``n + 1`` points."""
    res = {3: 8, 4: 5, 5: 4, 6: 3}.get(n, 1 if n > 6 else 16)
    out = [np.full(n, 1.0 / n)]
    for i in range(n):
        d0 = np.full(n, 1.0)
        d0[i] = 1.0 + n
        out.append(d0 / d0.sum())
    if res > 1:
        for c in itertools.product(range(res + 1), repeat=n - 1):
            if sum(c) <= res:
                # pulled slightly inside: on a face of the orthant the residual is even
                # in the angle leaving it, so a start exactly there could never leave
                lattice = np.array([*c, res - sum(c)], dtype=float) / res
                out.append(0.9 * lattice + 0.1 / n)
    return out


def _normalize_last(a: np.ndarray) -> np.ndarray:
    last = a[-1]
    if abs(last) < 1e-12:
        last = 1e-12 if last >= 0 else -1e-12
    return a / last


def _root_directions(phi: np.ndarray) -> np.ndarray:
    """:func:`_root_direction` for a stack of angle vectors (rows), same arithmetic."""
    k, n1 = phi.shape
    u = np.empty((k, n1 + 1))
    s = np.ones(k)
    cos, sin = np.cos(phi), np.sin(phi)
    for i in range(n1):
        u[:, i] = s * cos[:, i]
        s = s * sin[:, i]
    u[:, -1] = s
    return u


#: relative step of the forward differences (what ``least_squares`` uses for '2-point')
_FD_REL_STEP = np.finfo(np.float64).eps ** 0.5


class _Residuals:
    """Criterion 1 residuals ``a'(d) - a''(d)`` (first n-1 entries, last one 1) [Remark 2].

    ``u`` is evaluated by :func:`_root_direction`, the two kernel vectors by
    :func:`surface_point`; the arithmetic is the same per direction, but every
    SVD of one call (both matrices, and for :meth:`jac` every perturbed
    direction) goes through one stacked ``numpy.linalg.svd``. :meth:`jac` is the
    forward-difference Jacobian ``least_squares`` would form for ``jac='2-point'``
    (step ``sqrt(eps) * sign(x) * max(1, |x|)``, ``(f(x + h e_i) - f(x)) / h_i``),
    with the n-1 perturbed directions evaluated together.
    """

    def __init__(self, l1: np.ndarray, l2: np.ndarray) -> None:
        self.pair = np.stack([l1, l2])                    # (2, n, n)
        self._lin_t: dict[int, np.ndarray] = {}            # k -> (2k, n, n) stack of L^-T
        self._last: tuple[bytes, np.ndarray] | None = None

    def _stack(self, u: np.ndarray) -> np.ndarray:
        """Rows ``a1(u_k) - a2(u_k)`` (first n-1 entries) for a stack of ``u``."""
        k, n = u.shape
        mats = (self.pair[None, :, :, :] * u[:, None, None, :]).reshape(2 * k, n, n)
        p = np.linalg.svd(mats)[0][:, :, 0:1]                           # (2k, n, 1)
        # a = L^-T p and ||a||^2, as the same BLAS products, one matrix at a time
        lin_t = self._lin_t.get(k)
        if lin_t is None:
            lin = np.broadcast_to(self.pair, (k, 2, n, n)).reshape(2 * k, n, n)
            lin_t = self._lin_t[k] = np.swapaxes(lin, 1, 2)
        a = np.matmul(lin_t, p)[:, :, 0]
        nrm = np.matmul(a[:, None, :], a[:, :, None])[:, 0, 0]
        a = a / np.sqrt(nrm)[:, None]
        last = a[:, -1:]
        tiny = np.abs(last) < 1e-12
        if tiny.any():
            last = np.where(tiny, np.where(last >= 0, 1e-12, -1e-12), last)
        a = a / last
        return a[0::2, :-1] - a[1::2, :-1]

    def __call__(self, phi: np.ndarray) -> np.ndarray:
        f = self._stack(_root_direction(phi)[None, :])[0]
        self._last = (phi.tobytes(), f)
        return f

    def jac(self, phi: np.ndarray) -> np.ndarray:
        x0 = np.asarray(phi, dtype=np.float64)
        if self._last is not None and self._last[0] == x0.tobytes():
            f0 = self._last[1]
        else:
            f0 = self(x0)
        n1 = x0.size
        sign = (x0 >= 0).astype(float) * 2 - 1
        h = _FD_REL_STEP * sign * np.maximum(1.0, np.abs(x0))
        pert = np.repeat(x0[None, :], n1, axis=0)
        idx = np.arange(n1)
        pert[idx, idx] = x0 + h
        dx = (x0 + h) - x0
        fs = self._stack(_root_directions(pert))              # row i: f(x0 + h_i e_i)
        return ((fs - f0[None, :]) / dx[:, None]).T


def solve(sigma1: np.ndarray, sigma2: np.ndarray) -> dict[str, Any]:
    """Criterion 1 over the directions of the noise space (see the module docstring).

    Both matrices must be positive definite. Returns ``a`` (mean, Remark 3),
    ``a1``, ``a2`` (last coefficient 1), ``distance`` (``||a1 - a2||``),
    ``noise1``, ``noise2`` (the points of ``S(Sigma_1)``, ``S(Sigma_2)`` along the
    chosen direction), ``noise`` (their mean), ``direction`` and ``flags``.
    """
    from scipy.optimize import least_squares
    n = sigma1.shape[0]
    l1 = np.linalg.inv(np.linalg.cholesky(sigma1))
    l2 = np.linalg.inv(np.linalg.cholesky(sigma2))
    resid = _Residuals(l1, l2)

    dirs = _start_directions(n)
    u0 = np.sqrt(np.array(dirs))
    scores = np.sum((_kernels(l1, u0) - _kernels(l2, u0)) ** 2, axis=1)
    order = np.argsort(scores, kind="stable")
    best_x, best_cost = None, np.inf
    for i in order[:_N_POLISH]:
        fit = least_squares(resid, _angles(dirs[i]), jac=resid.jac, method="lm", xtol=1e-13,
                            ftol=1e-13, gtol=1e-13, max_nfev=200 * n)
        x, cost = fit.x, float(2.0 * fit.cost)
        if cost < best_cost:
            best_x, best_cost = x, cost
        if best_cost < 1e-28:          # an exact common solution: nothing can beat it
            break
    assert best_x is not None
    u = _root_direction(best_x)
    d = u * u
    lam1, u1 = surface_point(l1, u)
    lam2, u2 = surface_point(l2, u)
    flags: list[str] = []
    if min(abs(u1[-1]), abs(u2[-1])) < 1e-9:
        flags.append("last_coefficient_near_zero")
    a1 = _normalize_last(u1)
    a2 = _normalize_last(u2)
    if np.any(d < 1e-10):
        flags.append("zero_noise_component")
    p1, p2 = lam1 * d, lam2 * d
    return {
        "a": 0.5 * (a1 + a2),
        "a1": a1,
        "a2": a2,
        "distance": float(np.linalg.norm(a1 - a2)),
        "noise": 0.5 * (p1 + p2),
        "noise1": p1,
        "noise2": p2,
        "direction": d,
        "flags": flags,
    }


class FrischPair(Estimator):
    """Criterion 1: unique Frisch solution from two independent experiments."""

    kind: ClassVar[str] = "frisch-pair"
    #: the Levenberg-Marquardt search from n + 2 starts costs ~n^5 (SVDs in a
    #: forward-difference Jacobian); measured at 600 rows: n = 10 0.03 s, n = 12
    #: 2.3 s, n = 20 9.5 s, n = 32 ~100 s (docs/estimators/toolbox.md)
    cost_caps: ClassVar[dict[str, int]] = {"n": 12}
    preload = ("scipy.optimize",)
    ConfigClass: ClassVar[type[Config]] = PairConfig
    row_recursive: ClassVar[bool] = True
    columns: ClassVar[str] = "g, x1..xn (g = 0 or 1: which experiment)"
    invalid_configs: ClassVar[list[tuple[dict[str, Any], str]]] = [
        ({"n": 1}, "n"),
        ({"n": 2.5}, "n"),
        ({"n": None}, "n"),
        ({"n": 33}, "n"),
    ]

    config: PairConfig

    @property
    def width(self) -> int:
        return int(self.config.n) + 1

    def _init_state(self) -> None:
        n = int(self.config.n)
        self._s = np.zeros((2, n, n))
        self._count = np.zeros(2, dtype=np.int64)
        self._cache: tuple[int, dict[str, Any]] | None = None

    def _update(self, x: np.ndarray) -> None:
        g = x[:, 0]
        bad = (g != 0.0) & (g != 1.0)
        if bad.any():
            i = int(np.nonzero(bad)[0][0])
            raise RowsError(f"row {i}: first column g must be 0 or 1, got {g[i]!r}",
                            code="bad_rows")
        s = self._s.copy()
        count = self._count.copy()
        for k in (0, 1):
            rows = x[g == float(k), 1:]
            s[k] = accumulate_outer(s[k], rows)
            count[k] += rows.shape[0]
        self._s, self._count = s, count
        self._cache = None

    def _get_state(self) -> dict[str, Any]:
        return {"s": self._s.copy(), "count": self._count.copy()}

    def _set_state(self, data: dict[str, Any]) -> None:
        n = int(self.config.n)
        s = np.array(data["s"], dtype=np.float64)
        count = np.array(data["count"], dtype=np.int64)
        if s.shape != (2, n, n) or count.shape != (2,):
            raise ConfigError("state", "state arrays do not match the config")
        self._s, self._count = s, count
        self._cache = None

    def _estimate(self) -> dict[str, Any]:
        if self._cache is not None and self._cache[0] == self.samples:
            return dict(self._cache[1])
        out = self._compute()
        self._cache = (self.samples, out)
        return dict(out)

    def _compute(self) -> dict[str, Any]:
        n = int(self.config.n)
        base: dict[str, Any] = {"samples1": int(self._count[0]), "samples2": int(self._count[1])}
        for k in (0, 1):
            if self._count[k] < n:
                return {**base, "ready": False,
                        "reason": f"experiment g={k} has {int(self._count[k])} rows, "
                                  f"needs at least n = {n}"}
        sig = [self._s[k] / self._count[k] for k in (0, 1)]
        sig = [0.5 * (m + m.T) for m in sig]
        for k in (0, 1):
            ev = np.linalg.eigvalsh(sig[k])
            if not ev[0] > 1e-12 * max(ev[-1], 1e-300):
                return {**base, "ready": False,
                        "reason": f"covariance of experiment g={k} is not positive definite "
                                  "(noise-free or collinear data)"}
        return {**base, "ready": True, **solve(sig[0], sig[1])}

    @classmethod
    def example_config(cls) -> dict[str, Any]:
        return {"n": 3}

    @classmethod
    def simulate(cls, config: dict[str, Any], n_rows: int, rng: np.random.Generator) -> np.ndarray:
        """Alternating experiments; for ``n = 3`` the Part I example with unit-variance noise.

        Noise-free rows are drawn with the Table 1 covariances (``n = 3``) or, for
        other ``n``, with two random covariances sharing the relation
        ``a = (1, ..., 1)``; unit-variance white noise is added to every variable.
        """
        cfg = PairConfig.from_dict(config)
        n = int(cfg.n)
        if n == 3:
            covs = [TABLE1_SIGMA1, TABLE1_SIGMA2]
        else:
            a = np.ones(n)
            basis = np.linalg.svd(a[None, :])[2][1:]          # (n-1, n), orthogonal to a
            covs = []
            for k in range(2):
                c = np.random.default_rng(100 + k).standard_normal((n - 1, n - 1))
                covs.append(basis.T @ (c @ c.T + np.eye(n - 1)) @ basis)
        g = (np.arange(n_rows) % 2).astype(float)
        x = np.empty((n_rows, n))
        for k in (0, 1):
            lam, v = np.linalg.eigh(covs[k])
            f = v * np.sqrt(np.clip(lam, 0.0, None))
            idx = g == k
            x[idx] = rng.standard_normal((int(idx.sum()), n)) @ f.T
        x += rng.standard_normal((n_rows, n))
        return np.column_stack([g, x])
