"""Gradient-based recursive Frisch scheme (RFS paper sections 4.2-4.4 and Appendix A).

Linden, Vinsonneau and Burnham, "Gradient-based approaches for recursive
Frisch scheme identification". One iteration of each iterative procedure per
sample, a fixed amount of work per sample (requirement P1) of O(n^2) flops
(``n = na + nb + 1``; plus ``n_zeta n`` for eq. 25b) and no eigen-decomposition,
matrix inverse or linear solve after the initialisation. Per sample (Appendix
A, step 5):

a) eq. 26        ``gamma_k``;
b) eq. 25        ``Sigma_phibar`` and ``Sigma_zeta_phibar`` (one rank-one update);
c) eq. 36        normalised-gain RLS: ``theta_LS`` and ``P_k ~ Sigma_phi^-1``
                 (``P_0 = (p0/s^2) I``, ``s^2`` the mean square of the first regressor);
d) eq. 43-48     steepest-descent step on ``sigma_u`` with step ``mu_u``, projected
                 into ``[0, sigma_u_max]`` (Remark 6, eq. 49a);
e) eq. 37-42     conjugate-gradient tracking of ``lambda_min(A_k) = sigma_y``,
                 projected into ``[0, sigma_y_max]`` (eq. 49b), with the accuracy
                 measure ``rho_k = ||r_k||^2`` and re-initialisation (Remark 4);
                 the step along ``psi_{k-1}`` is eq. 41 (``cg_step = "paper"``) or
                 the exact minimiser of the Rayleigh quotient on that line (``"exact"``,
                 the default: it tracks about five times closer);
f) eq. 34        bias compensation ``theta_k = theta_LS + P_k D_k theta_{k-1}``.

How the inverses are avoided
----------------------------
* ``A_k`` (eq. 17) contains ``(Sigma_u - sigma_u I)^-1``. By the Schur complement
  ``lambda_min(A_k) = min_x x^T K x / x^T E x`` over ``x`` in ``R^n``, with ``K =
  Sigma_phibar - diag(0, sigma_u I_nb)`` and ``E = diag(I_{na+1}, 0)``; the
  minimiser is ``x = [abar; -(Sigma_u - sigma_u I)^-1 Sigma_uy abar]`` (a multiple
  of ``thetabar``). The CG iteration (39)-(42) runs on this pencil: ``xbar = x /
  (x^T E x)^{1/2}`` (39b), ``sigma_y = xbar^T K xbar`` (39c), ``r = sigma_y E xbar
  - K xbar`` (40a) and (40b), (41) with ``K`` for ``A_k``. The ``E`` part of
  ``xbar`` is the normalised eigenvector of ``A_k``; only products with
  ``Sigma_phibar`` are needed.
* The bounds of eq. 50a and 50b are tracked the same way, as the smallest
  eigenvalues of the pencils ``(Sigma_phibar, diag(0, I_nb))`` and
  ``(Sigma_phibar, diag(I_{na+1}, 0))``. The three trackers share one product
  ``Sigma_phibar @ [x psi r]`` (n x 9) and one Gram matrix, from which every
  scalar of (39)-(41) follows; the new ``x, psi, r`` are one product with a
  9-column coefficient matrix.
* The gradient (44) is ``c^T (Sigma_phi - D_{k-1})^-1 dJ/dtheta`` with ``c =
  [(d sigma_y/d sigma_u) a; b]`` (eq. 47). ``v = (Sigma_phi - D_{k-1})^-1 c`` (that
  is ``d theta / d sigma_u`` along the curve) is tracked as ``v_k = P_k (c_k +
  D_{k-1} v_{k-1})``, one fixed-point step per sample of ``(Sigma_phi - D) v = c``
  -- the same iteration eq. 34 applies to ``theta``; it contracts while
  ``Sigma_phi - D > 0``. Then ``h = Sigma_2 v`` gives ``dJ/dsigma_u = 2 h^T
  (Sigma_zeta_phibar thetabar)`` (eq. 44, 46) and, for free, the Gauss-Newton
  curvature ``J'' ~ 2 h^T h``. The step of eq. 43 is ``mu_k = mu_u / J''``
  (``step_rule = "normalised"``, a time-varying step as eq. 43 allows, scale
  free) or the paper's constant ``mu_k = mu_u`` (``"constant"``; 0.05 in the
  paper's example, but too large for other systems, where it oscillates between
  the bounds).
* Limits: eq. 34 and the ``v`` iteration contract like ``rho(Sigma_phi^-1 D)``;
  when ``Sigma_phi - D`` is nearly singular (high orders, near pole-zero
  cancellation) they converge slowly and ``theta`` wanders even though
  ``sigma_u`` and ``sigma_y`` are tracked well.
* eq. 47c is used with ``abar = [1 a^T]^T``: ``d sigma_y / d sigma_u = -b^T b /
  abar^T abar`` (the derivative of ``lambda_min(A)`` along the curve; with
  ``a^T a`` as printed the slope would be wrong).

Initialisation (Appendix A, steps 2-4): RLS and covariances start at the first
complete regressor (``gamma_1 = 1``; RLS with ``P_0 = p0 I`` and one prior
sample of weight). After ``n_init`` regressors, and once ``Sigma_phibar`` is
positive definite, the trackers start from exact eigenvectors (step 3a, "e.g.
via SVD") and ``sigma_u`` from ``sigma_u0`` or, by default, from the offline
Yule-Walker Frisch solution of the data so far. That one-off solve is the only
decomposition.
"""

from __future__ import annotations

from math import sqrt
from typing import Any

import numpy as np

# scipy is imported inside the functions that use it: importing it costs
# ~75 MB of RSS, which a daemon whose sessions never call them need not pay.
from ._blocks import Blocks
from ._frisch import FrischProblem
from ._linalg import Singular
from ._rfs_scalars import _CPOS, _GIDX, TINY, _cg_scalars
from ._rls import PSD_EVERY, WINDUP, psd_repaired

MARGIN = 1e-6          # sigma_u is kept below (1 - MARGIN) * sigma_u_max

class RFSCore:
    """State and recursion of the RFS for stacked regressors ``[phibar; zeta]``."""

    def __init__(self, na: int, nb: int, n_zeta: int, lam: float, mu_u: float,
                 sigma_u0: float | None, n_init: int, p0: float, reinit_tol: float,
                 sigma_u_bound: float | None, sigma_y_bound: float | None,
                 cg_step: str = "exact", cg_iterations: int = 1,
                 step_rule: str = "normalised") -> None:
        self.normalised = step_rule == "normalised"
        self.na, self.nb, self.nz = na, nb, n_zeta
        self.exact_step = cg_step == "exact"
        self.cg_iterations = cg_iterations
        n = na + nb + 1
        self.n = n
        self.lam, self.mu_u, self.sigma_u0 = lam, mu_u, sigma_u0
        self.n_init, self.reinit_tol, self.p0 = n_init, reinit_tol, p0
        self.su_bound = np.inf if sigma_u_bound is None else float(sigma_u_bound)
        self.sy_bound = np.inf if sigma_y_bound is None else float(sigma_y_bound)
        ey = np.r_[np.ones(na + 1), np.zeros(nb)]
        eu = 1.0 - ey
        # pencil masks per column of [x psi r]: tracker 0 -> eq. 50a, 1 -> eq. 50b, 2 -> sigma_y
        self.em9 = np.tile(np.column_stack([eu, ey, ey]), (1, 3))
        self._coef = np.zeros((27, 9))
        # ---- state
        self.c = np.zeros((n + n_zeta, n))          # [Sigma_phibar; Sigma_zeta_phibar]
        self.wc = 0.0
        self.P = np.eye(n - 1) * p0                 # RLS, eq. 36
        self.theta_ls = np.zeros(n - 1)
        self.W = 1.0
        self.Wd = 0.0
        self.V = 0.0
        self.pcap = WINDUP * (n - 1) * p0
        self.count = 0
        self.ready = False
        self.tb = np.r_[1.0, np.zeros(n - 1)]       # thetabar = [1, theta]
        self.dvec = np.zeros(n - 1)                 # diag of D_k, eq. 35
        self.su = 0.0
        self.sy = 0.0
        self.x9 = np.zeros((n, 9))                  # [x(3) psi(3) r(3)] of the trackers
        self.sig = np.zeros(3)                      # sigma_u_max, sigma_y_max, sigma_y (raw)
        self.wv = np.zeros(n - 1)
        self.rho = 0.0
        self.rho_rel = 0.0
        self.cost = 0.0
        self.grad = 0.0
        self.reinits = 0
        self.projections = 0
        self.degenerate = 0
        self.init_failures = 0

    # ------------------------------------------------------------------ state
    _ARRAYS = ("c", "P", "theta_ls", "tb", "dvec", "x9", "sig", "wv")
    _FLOATS = ("wc", "W", "Wd", "V", "pcap", "su", "sy", "rho", "rho_rel", "cost", "grad")
    _INTS = ("count", "reinits", "projections", "degenerate", "init_failures")

    def get_state(self) -> dict[str, Any]:
        out: dict[str, Any] = {k: getattr(self, k).copy() for k in self._ARRAYS}
        out.update({k: float(getattr(self, k)) for k in self._FLOATS})
        out.update({k: int(getattr(self, k)) for k in self._INTS})
        out["ready"] = bool(self.ready)
        return out

    def set_state(self, d: dict[str, Any]) -> None:
        for k in self._ARRAYS:
            setattr(self, k, np.array(d[k], dtype=np.float64))
        for k in self._FLOATS:
            setattr(self, k, float(d[k]))
        for k in self._INTS:
            setattr(self, k, int(d[k]))
        self.ready = bool(d["ready"])

    @property
    def theta(self) -> np.ndarray:
        return self.tb[1:].copy()

    @property
    def sbar(self) -> np.ndarray:
        return self.c[:self.n].copy()

    @property
    def szp(self) -> np.ndarray:
        return self.c[self.n:].copy()

    # ---------------------------------------------------------- initialisation
    def _initialise(self) -> bool:
        """Appendix A steps 3-4 on the data so far; False if Sigma_phibar is singular."""
        na, nb = self.na, self.nb
        ny = na + 1
        s = self.sbar
        szp = self.szp
        try:
            prob = FrischProblem(Blocks(sbar=s, szp=szp), na, nb, 1)
            if self.sigma_u0 is None:
                su = float(prob.solve("yule-walker")["sigma_u"][0])
            else:
                su = float(self.sigma_u0)
            cap = min(float(prob.sigma_u_max[0]), self.su_bound) * (1.0 - MARGIN)
            su = min(max(su, 0.0), cap)
            pts = prob.points(np.array([[su]]), eq16b=True)
            s_y, s_yu, s_u = s[:ny, :ny], s[:ny, ny:], s[ny:, ny:]
            cuy = s_u - s_yu.T @ np.linalg.solve(s_y, s_yu)                # eq. 50a
            vu = np.linalg.eigh(0.5 * (cuy + cuy.T))[1][:, 0]
            x0 = np.r_[-np.linalg.solve(s_y, s_yu @ vu), vu]
            a0 = s_y - s_yu @ np.linalg.solve(s_u, s_yu.T)                 # eq. 50b
            vy = np.linalg.eigh(0.5 * (a0 + a0.T))[1][:, 0]
            x1 = np.r_[vy, -np.linalg.solve(s_u, s_yu.T @ vy)]
            tb = pts["thetabar"][0]                                        # eq. 42a guess
            x2 = tb / np.linalg.norm(tb[:ny])
            sy0 = float(pts["sigma_y"][0])
            dprev = np.r_[np.full(na, sy0), np.full(nb, su)]
            th0 = pts["theta"][0]
            cvec = np.r_[-(th0[na:] @ th0[na:]) / (1.0 + th0[:na] @ th0[:na]) * th0[:na],
                         th0[na:]]
            wv = np.linalg.solve(s[1:, 1:] - np.diag(dprev), cvec)
        except (Singular, np.linalg.LinAlgError):
            self.init_failures += 1
            return False
        x = np.column_stack([x0 / np.linalg.norm(x0[ny:]), x1 / np.linalg.norm(x1[:ny]), x2])
        kx = s @ x
        kx[ny:, 2] -= su * x[ny:, 2]
        em = self.em9[:, :3]
        sig = np.einsum("ij,ij->j", x, kx)
        r0 = sig * em * x - kx                                              # eq. 42b
        self.x9 = np.concatenate([x, r0, r0], axis=1)
        self.sig = sig
        self.tb = np.r_[1.0, pts["theta"][0]]
        self.su, self.wv = su, wv
        self.sy = float(min(max(sig[2], 0.0), sig[1], self.sy_bound))
        self.dvec = np.r_[np.full(na, self.sy), np.full(nb, su)]
        self.rho = float(r0[:, 2] @ r0[:, 2])
        self.ready = True
        return True

    # ------------------------------------------------------------- recursion
    def run(self, regs: np.ndarray, sigma_u: np.ndarray | None = None) -> None:
        """Appendix A step 5 for each row of ``regs = [phibar, zeta]`` (oldest first).

        ``sigma_u`` (optional, one value per row) replaces the gradient step
        (43)-(48), as in the paper's section 5 experiment ("the RFS utilises the
        same input measurement noise variance estimate as the exact algorithm").
        """
        from scipy.linalg.blas import daxpy, dger
        na, nb, n = self.na, self.nb, self.n
        ny = na + 1
        lam, mu = self.lam, self.mu_u
        em9, coef = self.em9, self._coef
        c = self.c
        sbar = c[:n]
        szp = c[n:]
        szp2 = c[n:, 1:]
        cscale = np.ones(na + nb)
        normalised = self.normalised
        P, th_ls, dvec = self.P, self.theta_ls, self.dvec
        su_bound, sy_bound, reinit_tol = self.su_bound, self.sy_bound, self.reinit_tol
        tb = self.tb
        theta = tb[1:]
        wc, W, Wd, V = self.wc, self.W, self.Wd, self.V
        gram_take = _GIDX
        cpos = _CPOS
        exact, iters = self.exact_step, self.cg_iterations
        for i in range(regs.shape[0]):
            v = regs[i]
            pb = v[:n]
            phi = pb[1:]
            y = -pb[0]
            if self.count == 0:                  # scale-free prior P_0 = (p0 / s^2) I
                s2 = float(phi @ phi) / (n - 1)
                if s2 > 0.0:
                    P[...] = np.eye(n - 1) * (self.p0 / s2)
                    self.pcap = WINDUP * (n - 1) * self.p0 / s2
            # a)-b) eq. 26 and 25: C <- (1 - gamma) C + gamma [phibar; zeta] phibar^T
            wc = lam * wc + 1.0
            gam = 1.0 / wc
            np.multiply(c, 1.0 - gam, out=c)
            dger(gam, pb, v, a=c.T, overwrite_a=1)
            # c) eq. 36
            lw = lam * W
            W = lw + 1.0
            Wd = lam * Wd + 1.0
            pphi = P @ phi
            den = max(float(phi @ pphi), 0.0) + lw    # P >= 0 up to rounding
            e = y - float(phi @ th_ls)
            daxpy(pphi, th_ls, a=e / den)
            vv = pphi * (1.0 / sqrt(den))
            dger(-1.0, vv, vv, a=P.T, overwrite_a=1)
            if lam == 1.0 or P.trace() < self.pcap:    # no wind-up (_rls.WINDUP)
                np.multiply(P, W / lw, out=P)
            V = lam * V + e * e * lw / den
            self.count += 1
            if self.count % PSD_EVERY == 0 and (fixed := psd_repaired(P)) is not None:
                P[...] = fixed                         # _rls.psd_repaired: (36c) stays PSD
            if not self.ready:
                if self.count >= self.n_init:
                    self.wc, self.W, self.Wd, self.V = wc, W, Wd, V
                    self._initialise()
                    tb = self.tb
                    theta = tb[1:]
                    dvec = self.dvec
                continue
            pscale = wc / W                            # P * pscale ~ Sigma_phi^-1, eq. 34
            # d) eq. 43-48 at thetabar_{k-1}, sigma_{k-1}, with Sigma^k
            e_zeta = szp @ tb
            self.cost = float(e_zeta @ e_zeta)                              # eq. 19
            th = theta.tolist()
            aa = bb = 0.0
            for k in range(na):
                aa += th[k] * th[k]
            for k in range(na, na + nb):
                bb += th[k] * th[k]
            dsy = -bb / (1.0 + aa)                                          # eq. 47c
            cscale[:na] = dsy
            # v ~ (Sigma_phi - D_{k-1})^-1 [dsy a; b]: one fixed-point step (eq. 47a-b)
            v = (P @ (theta * cscale + dvec * self.wv)) * pscale
            self.wv = v
            h = szp2 @ v                                     # d(Sigma_zeta_phibar thetabar)/d su
            grad = 2.0 * float(e_zeta @ h)                   # eq. 44 with eq. 46
            self.grad = grad
            if sigma_u is None:
                step = mu
                if normalised:
                    curv = 2.0 * float(h @ h)                # Gauss-Newton curvature of J
                    step = mu / curv if curv > TINY else 0.0
                su = self.su - step * grad                                  # eq. 43, 48
            else:
                su = float(sigma_u[i])
            cap = min(float(self.sig[0]), su_bound) * (1.0 - MARGIN)
            if su < 0.0 or su > cap:                                        # eq. 49a
                su = min(max(su, 0.0), max(cap, 0.0))
                self.projections += 1
            # e) eq. 39-41 for the three pencils
            for _ in range(iters):
                x9 = self.x9
                prod = sbar @ x9
                prod[ny:, 2::3] -= su * x9[ny:, 2::3]
                basis = np.concatenate((x9, x9 * em9, prod), axis=1)
                gl = (basis.T @ basis).take(gram_take).tolist()
                vals, sig, rho, kk2, bad = _cg_scalars(gl, exact)
                coef.flat[cpos] = vals
                self.x9 = basis @ coef
            self.sig = np.array(sig)
            cap = min(sig[0], su_bound) * (1.0 - MARGIN)
            if su > cap:                             # the bound of this step (eq. 49a, 50a)
                su = max(cap, 0.0)
                self.projections += 1
            sy = min(max(sig[2], 0.0), sig[1], sy_bound)                    # eq. 49b
            # f) eq. 34 with D_k
            dvec[:na] = sy
            dvec[na:] = su
            new = th_ls + (P @ (dvec * theta)) * pscale
            theta[:] = new
            self.su, self.sy = su, sy
            # Remark 4: accuracy measure rho_k and re-initialisation
            self.rho = rho
            self.rho_rel = rho / kk2 if kk2 > TINY else 0.0
            if bad:
                self.degenerate += 1
            if bad or self.rho_rel > reinit_tol:
                self._reinit_y(su, force=bad)
        self.wc, self.W, self.Wd, self.V = wc, W, Wd, V

    def _reinit_y(self, su: float, force: bool = False) -> None:
        """Remark 4 / eq. 42: re-initialise the sigma_y tracker.

        The CG direction restarts from the residual (42b); the vector itself is
        replaced by ``thetabar_k`` (42a; the eigenvector of ``A_k`` is part of the
        parameter vector) when that has the lower Rayleigh quotient, or when the
        tracked vector degenerated (``force``).
        """
        ny = self.na + 1
        tb = self.tb
        x = tb / sqrt(float(tb[:ny] @ tb[:ny]))
        kx = self.c[:self.n] @ x
        kx[ny:] -= su * x[ny:]
        lam0 = float(x @ kx)
        sig = self.sig.copy()
        if force or lam0 < sig[2]:
            r0 = -kx
            r0[:ny] += lam0 * x[:ny]
            self.x9[:, 2] = x
            self.x9[:, 8] = r0
            sig[2] = lam0
            self.sig = sig
        self.x9[:, 5] = self.x9[:, 8]
        self.reinits += 1
