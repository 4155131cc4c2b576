"""Offline dynamic Frisch scheme (white noise, SISO and MISO) and its selection criteria.

RFS paper (Linden, Vinsonneau and Burnham), section 3, eq. 9-23 and 50;
Guidorzi, Diversi and Soverini, Part II ("The Frisch scheme in the dynamic
case"), Theorem 1, eq. 13-19 (shifted relation), 20-29 (covariance matching),
30-37 (Yule-Walker) and "Multivariable Frisch identification" (MISO).

Notation (RFS paper eq. 4-6, 18): ``phibar = [-y_t, -y_{t-1} .. -y_{t-na},
u_{t-1} .. u_{t-nb}]`` (one ``u`` block per input in the MISO case),
``thetabar = [1, a_1 .. a_na, b_1 .. b_nb]`` so that ``(Sigma_phibar - Dbar)
thetabar = 0`` on the Frisch solutions, with ``Dbar = diag(sigma_y I_{na+1},
sigma_u1 I_nb, ..., sigma_um I_nb)`` (eq. 13, 15).

For given input noise variances ``sigma_u`` (eq. 16-17)::

    A(sigma_u)  = Sigma_y - Sigma_yu (Sigma_u - D_u)^-1 Sigma_uy        (17)
    sigma_y     = lambda_min(A(sigma_u))                                (16a)
    theta       = -(Sigma_phi - D)^-1 xi                                (16b)

and the admissible ``sigma_u`` are the points with ``Sigma_u|y - D_u >= 0``
where ``Sigma_u|y = Sigma_u - Sigma_uy Sigma_y^-1 Sigma_yu``; for one input
this is ``0 <= sigma_u <= sigma_u_max = lambda_min(Sigma_u|y)`` (eq. 50a), and
``sigma_y_max = lambda_min(A(0))`` (eq. 50b). Every admissible ``sigma_u`` gives
one point of the curve ``S(Sigma)`` of Part II Theorem 1; the criterion picks one.

Parametrisation used for the search: ``sigma_u = rho * t_max(d) * d`` with a
direction ``d`` in the positive orthant (hyperspherical angles, none for one
input), ``t_max(d)`` the distance to the boundary along ``d`` and ``rho`` in
``[0, 1]``; every point of the box ``(angles, rho)`` is admissible. One input:
a 25-point grid on ``rho`` then bounded Brent; several inputs: a grid then
bounded Nelder-Mead.

The covariance sub-blocks the criteria read (``window_lags``, ``Blocks``,
``extract_blocks``) are in ``_blocks``, the Yule-Walker references
``yw_gradient`` and ``yw_path`` (RFS eq. 44-47) in ``_yule_walker``, the raw
LAPACK calls in ``_linalg``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

# scipy is imported inside the functions that use it: importing it costs
# ~75 MB of RSS, which a daemon whose sessions never call them need not pay.
from ._blocks import Blocks
from ._linalg import Singular, _eigh_raw, _eigvalsh_raw, _lmin, _solve_raw, _sym

CRITERIA = ("yule-walker", "covariance-matching", "shifted-relation")
SINGULAR_RTOL = 1e-11
GRID = 25


class FrischProblem:
    """Frisch solutions of one ``Sigma_phibar`` (RFS paper eq. 16-17, 50)."""

    def __init__(self, blocks: Blocks, na: int, nb: int, m: int) -> None:
        self.blocks = blocks
        self.na, self.nb, self.m = na, nb, m
        self.ny = na + 1
        self.p = m * nb
        s = blocks.sbar
        ev = np.linalg.eigvalsh(s)
        if not np.all(np.isfinite(ev)) or ev[-1] <= 0 or ev[0] <= SINGULAR_RTOL * ev[-1]:
            raise Singular("Sigma_phibar is singular: input not persistently exciting (A4)")
        ny = self.ny
        self.sy = s[:ny, :ny]
        self.syu = s[:ny, ny:]
        self.su = s[ny:, ny:]
        self.sphi = s[1:, 1:]
        self.xi = s[1:, 0]
        cuy = _sym(self.su - self.syu.T @ np.linalg.solve(self.sy, self.syu))   # Sigma_u|y
        self.cuy_inv = _sym(np.linalg.inv(cuy))
        if m == 1:
            self._lu, self._qu = np.linalg.eigh(self.su)
            self._fu = self.syu @ self._qu
        self.sigma_y_max = max(_lmin(self.sy - self.syu @ np.linalg.solve(self.su, self.syu.T)),
                               0.0)                                          # eq. 50b
        self._one_point_setup()
        if m == 1:
            self.sigma_u_max = np.array([max(_lmin(cuy), 0.0)])              # eq. 50a
        else:
            # axis intercepts: largest sigma_ui with the other inputs noise-free
            self.sigma_u_max = np.array([
                1.0 / np.linalg.eigvalsh(self.cuy_inv[i * nb:(i + 1) * nb,
                                                      i * nb:(i + 1) * nb])[-1]
                for i in range(m)])

    # ------------------------------------------------------------- geometry
    def directions(self, angles: np.ndarray) -> np.ndarray:
        """Unit directions in the positive orthant from ``(G, m-1)`` angles."""
        g = angles.shape[0]
        d = np.ones((g, self.m))
        for j in range(self.m - 1):
            d[:, j] *= np.cos(angles[:, j])
            d[:, j + 1:] *= np.sin(angles[:, j])[:, None]
        return d

    def t_max(self, d: np.ndarray) -> np.ndarray:
        """Distance to the admissible boundary ``Sigma_u|y - D_u >= 0`` along ``d``."""
        if self.m == 1:
            return np.full(d.shape[0], self.sigma_u_max[0]) / d[:, 0]
        h = np.sqrt(np.repeat(d, self.nb, axis=1))                          # (G, p)
        c = h[:, :, None] * self.cuy_inv[None] * h[:, None, :]
        return 1.0 / np.linalg.eigvalsh(c)[:, -1]

    def sigma_u_of(self, params: np.ndarray) -> np.ndarray:
        """``(G, m)`` input noise variances from ``(G, m)`` params ``[angles.., rho]``."""
        if self.m == 1:
            return params[:, -1:] * self.sigma_u_max[None, :]
        d = self.directions(params[:, :-1])
        return (params[:, -1] * self.t_max(d))[:, None] * d

    # -------------------------------------------------------- Frisch points
    def points(self, sigma_u: np.ndarray, eq16b: bool = False) -> dict[str, np.ndarray]:
        """Frisch solution for each row of ``sigma_u`` (G, m): eq. 17, 16a and 16b.

        ``theta`` is read off the eigenvector ``abar`` of ``lambda_min(A)``:
        ``b = -(Sigma_u - D_u)^-1 Sigma_uy abar``, i.e. the kernel of
        ``Sigma_phibar - Dbar``, which is what eq. 16b computes; ``eq16b=True``
        evaluates eq. 16b literally (used for the reported solution).
        """
        g = sigma_u.shape[0]
        ny, p = self.ny, self.p
        if self.m == 1:
            # Sigma_u = Q diag(l) Q^T, so (Sigma_u - s I)^-1 = Q diag(1/(l - s)) Q^T: no solve
            gap = np.maximum(self._lu[None, :] - sigma_u[:, :1], 1e-300 + 1e-15 * self._lu[-1])
            inv = 1.0 / gap                                                 # (G, p)
            a_mat = self.sy[None] - np.einsum("ip,gp,jp->gij", self._fu, inv, self._fu)
        else:
            du = np.repeat(sigma_u, self.nb, axis=1)
            mm = self.su[None] - du[:, :, None] * np.eye(p)[None]
            z = np.linalg.solve(mm, np.broadcast_to(self.syu.T, (g, p, ny)))
            a_mat = self.sy[None] - self.syu[None] @ z                      # eq. 17
        evals, evecs = np.linalg.eigh(_sym(a_mat))
        sy = np.maximum(evals[:, 0], 0.0)                                   # eq. 16a
        x = evecs[:, :, 0]
        x0 = x[:, :1]
        abar = x / np.where(x0 == 0.0, 1.0, x0)
        if eq16b:
            du = np.repeat(sigma_u, self.nb, axis=1)
            dd = np.concatenate([np.repeat(sy[:, None], self.na, axis=1), du], axis=1)
            lhs = self.sphi[None] - dd[:, :, None] * np.eye(ny - 1 + p)[None]
            rhs = np.broadcast_to(self.xi, (g, self.xi.size))[..., None]
            theta = -np.linalg.solve(lhs, rhs)[..., 0]                      # eq. 16b
        else:
            if self.m == 1:
                b = -np.einsum("pq,gq->gp", self._qu, inv * (abar @ self._fu))
            else:
                b = -np.einsum("gpi,gi->gp", z, abar)
            theta = np.concatenate([abar[:, 1:], b], axis=1)
        tbar = np.concatenate([np.ones((g, 1)), theta], axis=1)
        return {"sigma_u": sigma_u, "sigma_y": sy, "theta": theta, "thetabar": tbar}

    # -------------------------------------------------------------- criteria
    def cost(self, criterion: str, pts: dict[str, np.ndarray]) -> np.ndarray:
        tb = pts["thetabar"]
        if criterion == "yule-walker":
            e = tb @ self.blocks.szp.T                                      # Sigma^h thetabar
            return np.einsum("gi,gi->g", e, e)                              # eq. 19 / 37
        if criterion == "covariance-matching":
            return self._cm_cost(pts)
        return self._sr_cost(pts)

    def _cm_cost(self, pts: dict[str, np.ndarray]) -> np.ndarray:
        """Part II eq. 22-29 with the residual of eq. 27: ``gamma_t = phibar_t^T thetabar``."""
        tb = pts["thetabar"]
        lagged = self.blocks.lagged
        k = lagged.shape[0]
        na, nb = self.na, self.nb
        abar = tb[:, :na + 1]
        sample = np.einsum("gi,kij,gj->gk", tb, lagged, tb)                 # eq. 27
        model = np.zeros_like(sample)
        for j in range(k):                                                  # eq. 22-24
            if j <= na:
                model[:, j] += pts["sigma_y"] * np.einsum(
                    "gi,gi->g", abar[:, j:], abar[:, :na + 1 - j])
            if j < nb:
                for i in range(self.m):
                    b = tb[:, na + 1 + i * nb:na + 1 + (i + 1) * nb]
                    model[:, j] += pts["sigma_u"][:, i] * np.einsum(
                        "gi,gi->g", b[:, j:], b[:, :nb - j])
        diff = model - sample
        return np.sqrt(np.einsum("gk,gk->g", diff, diff))                  # eq. 29

    def _sr_cost(self, pts: dict[str, np.ndarray]) -> np.ndarray:
        """Part II eq. 13-17 on the one-lag-larger covariance ``Sigma_{n+1}``."""
        s1 = self.blocks.sbar1
        na, nb, m = self.na, self.nb, self.m
        g = pts["thetabar"].shape[0]
        tb = pts["thetabar"]
        d1 = np.concatenate([np.repeat(pts["sigma_y"][:, None], na + 2, axis=1)]
                            + [np.repeat(pts["sigma_u"][:, i:i + 1], nb + 1, axis=1)
                               for i in range(m)], axis=1)                  # Dbar_{n+1}(P')
        s1_inv = self._s1_inv()
        h = np.sqrt(d1)
        c = h[:, :, None] * s1_inv[None] * h[:, None, :]
        lam = np.linalg.eigvalsh(_sym(c))[:, -1]
        scale = np.where(lam > 0, 1.0 / np.where(lam > 0, lam, 1.0), 0.0)  # P'' = scale * P'
        v1 = np.zeros((g, s1.shape[0]))
        v2 = np.zeros_like(v1)
        v1[:, :na + 1] = tb[:, :na + 1]
        v2[:, 1:na + 2] = tb[:, :na + 1]
        for i in range(m):
            src = tb[:, na + 1 + i * nb:na + 1 + (i + 1) * nb]
            off = na + 2 + i * (nb + 1)
            v1[:, off:off + nb] = src                                       # eq. 14
            v2[:, off + 1:off + nb + 1] = src                               # eq. 15
        shat = s1[None] - scale[:, None, None] * (d1[:, :, None] * np.eye(s1.shape[0])[None])
        return (np.einsum("gi,gij,gj->g", v1, shat, v1)
                + np.einsum("gi,gij,gj->g", v2, shat, v2))                  # eq. 17

    def _s1_inv(self) -> np.ndarray:
        if not hasattr(self, "_s1i"):
            s1 = self.blocks.sbar1
            ev = np.linalg.eigvalsh(s1)
            if ev[0] <= SINGULAR_RTOL * ev[-1]:
                raise Singular("one-lag-larger covariance is singular")
            self._s1i = _sym(np.linalg.inv(s1))
        return self._s1i

    # ------------------------------------------------------ one-point path
    def _one_point_setup(self) -> None:
        """Invariants of :meth:`_point_one` and :meth:`_sr_cost_one`."""
        na, nb = self.na, self.nb
        self._sy1, self._syu1, self._syu_t = self.sy[None], self.syu[None], self.syu.T[None]
        self._su_flat = self.su.reshape(-1)
        dst1, dst2 = list(range(na + 1)), list(range(1, na + 2))   # eq. 14, 15
        for i in range(self.m):
            off = na + 2 + i * (nb + 1)
            dst1 += range(off, off + nb)
            dst2 += range(off + 1, off + nb + 1)
        self._v_dst = (np.array(dst1, dtype=np.intp), np.array(dst2, dtype=np.intp))

    def _point_one(self, params: np.ndarray) -> tuple[list[float], float, np.ndarray] | None:
        """:meth:`points` of :meth:`sigma_u_of` for one parameter vector, several inputs.

        Returns ``(sigma_u, sigma_y, thetabar (1, n))`` computed with the same
        floating-point operations as the stacked path (eq. 17, 16a and the kernel
        form of 16b), without its stacking overhead: ``D_u`` only touches the
        diagonal, so ``Sigma_u - D_u`` is a copy with the diagonal reduced (the
        off-diagonal ``x - 0 * d`` of the stacked form is ``x``); the LAPACK
        calls and reductions see the same matrices and shapes. None when some
        intermediate is not finite (the stacked path then decides).
        """
        m, nb, p, ny = self.m, self.nb, self.p, self.ny
        ang = params[:-1]
        cos, sin = np.cos(ang).tolist(), np.sin(ang).tolist()
        d = []
        acc = 1.0
        for j in range(m - 1):                                  # directions()
            d.append(acc * cos[j])
            acc = acc * sin[j]
        d.append(acc)
        h = np.sqrt(np.array([v for v in d for _ in range(nb)]))       # t_max()
        c = h[:, None] * self.cuy_inv * h[None, :]
        lam = float(_eigvalsh_raw(c)[-1])
        t = float(params[-1]) * (1.0 / lam)
        if not math.isfinite(t):
            return None
        sigma_u = [t * v for v in d]
        mm = self._su_flat.copy()
        mm[::p + 1] -= np.array([v for v in sigma_u for _ in range(nb)])
        z = _solve_raw(mm.reshape(1, p, p), self._syu_t)       # (1, p, ny)
        a_mat = self._sy1 - self._syu1 @ z                      # eq. 17
        evals, evecs = _eigh_raw(0.5 * (a_mat + a_mat.transpose(0, 2, 1)))
        e0 = float(evals[0, 0])
        sy = e0 if (e0 >= 0.0 or e0 != e0) else 0.0             # eq. 16a, np.maximum(e0, 0)
        x = evecs[:, :, 0]
        x0 = float(x[0, 0])
        abar = x / (1.0 if x0 == 0.0 else x0)
        tbar = np.empty((1, ny + p))
        tbar[:, :ny] = abar
        tbar[0, 0] = 1.0
        tbar[:, ny:] = -np.einsum("gpi,gi->gp", z, abar)
        return sigma_u, sy, tbar

    def _sr_cost_one(self, sigma_u: list[float], sy: float, tb: np.ndarray) -> float | None:
        """:meth:`_sr_cost` for one point, the same operations (None: not finite)."""
        na, nb = self.na, self.nb
        s1 = self.blocks.sbar1
        d1 = [sy] * (na + 2)
        for v in sigma_u:
            d1 += [v] * (nb + 1)                                 # Dbar_{n+1}(P')
        d1a = np.array(d1)
        h = np.sqrt(d1a)
        c = h[:, None] * self._s1_inv() * h[None, :]
        lam = float(_eigvalsh_raw(0.5 * (c + c.T))[-1])
        scale = 1.0 / lam if lam > 0 else 0.0                   # P'' = scale * P'
        if not (math.isfinite(scale) and math.isfinite(sy)):
            return None
        size = s1.shape[0]
        v = np.zeros((2, size))
        dst1, dst2 = self._v_dst
        v[0, dst1] = tb[0]                                       # eq. 14
        v[1, dst2] = tb[0]                                       # eq. 15
        shat = s1.copy()
        shat.reshape(-1)[::size + 1] -= scale * d1a
        shat = shat[None]
        v1, v2 = v[0:1], v[1:2]
        return float(np.einsum("gi,gij,gj->g", v1, shat, v1)[0]
                     + np.einsum("gi,gij,gj->g", v2, shat, v2)[0])  # eq. 17

    def _value(self, criterion: str, params: np.ndarray) -> float:
        """The criterion at one parameter vector, as :meth:`evaluate` computes it."""
        one = self._point_one(params) if self.m > 1 else None
        if one is not None or self.m == 1:
            v = None
            if one is not None and criterion == "shifted-relation":
                v = self._sr_cost_one(*one)
            if v is None:
                if one is None:
                    pts = self.points(self.sigma_u_of(params.reshape(1, self.m)))
                else:
                    su, sy, tb = one
                    pts = {"sigma_u": np.array([su]), "sigma_y": np.array([sy]),
                           "theta": tb[:, 1:], "thetabar": tb}
                v = float(self.cost(criterion, pts)[0])
            if math.isfinite(v):
                return v
        # something was not finite: the stacked path decides (it raises where it raised)
        cost, _ = self.evaluate(criterion, params.reshape(1, self.m))
        return float(cost[0])

    # ---------------------------------------------------------------- search
    def evaluate(self, criterion: str, params: np.ndarray, eq16b: bool = False
                 ) -> tuple[np.ndarray, dict]:
        pts = self.points(self.sigma_u_of(params), eq16b)
        return self.cost(criterion, pts), pts

    def solve(self, criterion: str) -> dict[str, Any]:
        """Minimise the criterion over the admissible set (RFS paper eq. 23)."""
        from scipy.optimize import minimize, minimize_scalar
        m = self.m
        if m == 1:
            grid = np.linspace(0.0, 1.0, GRID)[:, None]
        else:
            n_ang = 7 if m == 2 else 4
            axes = [np.linspace(0.0, np.pi / 2, n_ang)] * (m - 1) + [np.linspace(0.0, 1.0, 9)]
            grid = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
        costs, _ = self.evaluate(criterion, grid)
        costs = np.where(np.isfinite(costs), costs, np.inf)
        best = int(np.argmin(costs))
        x_best, j_best = grid[best].copy(), float(costs[best])

        def f(x: np.ndarray) -> float:
            v = self._value(criterion, np.asarray(x, dtype=np.float64).reshape(m))
            return v if math.isfinite(v) else np.inf

        if m == 1:
            lo = float(grid[max(best - 1, 0), 0])
            hi = float(grid[min(best + 1, GRID - 1), 0])
            res = minimize_scalar(lambda r: f(np.array([r])), bounds=(lo, hi),
                                  method="bounded", options={"xatol": 1e-12})
            if float(res.fun) < j_best:
                x_best, j_best = np.array([float(res.x)]), float(res.fun)
        else:
            bounds = [(0.0, np.pi / 2)] * (m - 1) + [(0.0, 1.0)]
            scale = float(np.median(costs[np.isfinite(costs)])) if np.isfinite(costs).any() else 1
            res = minimize(f, x_best, method="Nelder-Mead", bounds=bounds,
                           options={"xatol": 1e-8, "fatol": 1e-13 * max(scale, 1e-300),
                                    "maxiter": 600 * m})
            if float(res.fun) < j_best:
                x_best, j_best = np.asarray(res.x, dtype=np.float64), float(res.fun)
        cost, pts = self.evaluate(criterion, x_best.reshape(1, m), eq16b=True)
        flags = []
        rho = float(x_best[-1])
        if rho <= 1e-9:
            flags.append("boundary:sigma_u=0")
        elif rho >= 1 - 1e-9:
            flags.append("boundary:sigma_y=0")
        return {
            "theta": pts["theta"][0],
            "sigma_y": float(pts["sigma_y"][0]),
            "sigma_u": pts["sigma_u"][0],
            "cost": float(cost[0]),
            "params": x_best,
            "flags": flags,
        }

    def curve(self, n_points: int, params: np.ndarray | None = None) -> dict[str, Any]:
        """``n_points`` points of ``S(Sigma)`` (Part II Theorem 1), ``sigma_u`` from 0 to max.

        Several inputs: along the ray through ``params`` (the optimum's direction).
        """
        rho = np.linspace(0.0, 1.0, n_points)
        if self.m == 1:
            grid = rho[:, None]
        else:
            ang = np.zeros(self.m - 1) if params is None else params[:-1]
            grid = np.concatenate([np.repeat(ang[None], n_points, 0), rho[:, None]], axis=1)
        pts = self.points(self.sigma_u_of(grid))
        su = pts["sigma_u"][:, 0] if self.m == 1 else pts["sigma_u"]
        return {"sigma_u": su, "sigma_y": pts["sigma_y"]}
