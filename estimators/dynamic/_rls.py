"""Normalised-gain recursive least squares with forgetting (RFS paper eq. 24-26, 28-30, 36).

Linden, Vinsonneau and Burnham, "Gradient-based approaches for recursive
Frisch scheme identification", section 4.2; Ljung (1999), section 11.2.

Regression (eq. 28): ``y_k = phi_k^T theta + e_k`` with ``phi_k = [-y_{k-1} ..
-y_{k-na}, u_{k-1} .. u_{k-nb}]``. With ``gamma_k = 1/W_k``, ``W_k = lambda
W_{k-1} + 1`` (eq. 26) the recursion (36) is::

    L_k   = P_{k-1} phi_k / (phi_k^T P_{k-1} phi_k + (1-gamma_k)/gamma_k)       (36b)
    theta = theta + L_k (y_k - phi_k^T theta)                                 (36a)
    P_k   = (P_{k-1} - P_{k-1} phi phi^T P_{k-1} / (...)) / (1 - gamma_k)          (36c)

so that ``P_k`` is the inverse of the *normalised* covariance ``R_k = S_k/W_k``
(``S_k = lambda S_{k-1} + phi_k phi_k^T``). The recursion starts from ``P_0 =
(p0 / s^2) I`` with prior weight ``W_0 = 1``, ``s^2 = phi_1^T phi_1 / p`` the
mean square of the first regressor (scale free): ``S_0 = (s^2/p0) I``, a ridge
that forgetting washes out; with ``lambda = 1``, ``theta_k`` is exactly the
ridge-regularised LS estimate of eq. 29. ``(1-gamma_k)/gamma_k = lambda W_{k-1}``
and ``1/(1-gamma_k) = W_k / (lambda W_{k-1})`` are used in that form. With
``lambda < 1`` and a regressor that stops exciting some direction, ``P`` grows
like ``lambda^-k`` there (covariance wind-up); the factor ``1/(1-gamma_k)`` is
skipped while ``trace P`` exceeds ``WINDUP`` times its prior value.

The LS loss ``V_k = sum_i beta_i^k (y_i - phi_i^T theta_k)^2`` (plus the prior
term) follows the classical identity ``V_k = lambda V_{k-1} + e_k^2 lambda W_{k-1}
/ (phi^T P phi + lambda W_{k-1})`` with the a-priori error ``e_k``.

The covariance form of (36c) is not positive semi-definite by construction: a
row far larger than the rest (1e10 against rows of order 1) leaves eigenvalues
of ``P`` at the rounding level of its largest, and rounding can make one of them
negative. Forgetting then scales it up like ``lambda^-k``, and the subtraction
in (36c) drives a negative direction further from zero, so ``theta`` diverges
to overflow. Which BLAS kernel rounds decides whether that happens (OpenBLAS's
AVX-512 kernels did, its Haswell kernels did not, on the same rows). Every
``PSD_EVERY`` rows of the stream (counted from its first row, so that the result
does not depend on how the rows are batched), :func:`psd_repaired` looks at the
spectrum and, only where an eigenvalue is negative, lifts the eigenvalues below
rounding level to ``p * eps * max |lambda|``. On a stream whose ``P`` stays
semi-definite nothing changes, to the bit.
"""

from __future__ import annotations

from math import isfinite, sqrt
from typing import Any

import numpy as np

WINDUP = 1e10   # forgetting stops scaling P up beyond WINDUP x its prior (no excitation)
PSD_EVERY = 32  # rows between the checks that P is still positive semi-definite


def psd_repaired(P: np.ndarray) -> np.ndarray | None:
    """``P`` with its eigenvalues lifted to ``p * eps * max |lambda|``, or None if PSD.

    ``None`` also where ``P`` is not finite (the kind's flags report that). The
    repaired matrix is exactly symmetric.
    """
    if not isfinite(float(P.sum())) or np.linalg.eigvalsh(P)[0] >= 0.0:
        return None
    ev, vec = np.linalg.eigh(P)
    floor = P.shape[0] * np.finfo(np.float64).eps * float(np.abs(ev).max())
    fixed = (vec * np.maximum(ev, floor)) @ vec.T
    return 0.5 * (fixed + fixed.T)


class RLSCore:
    """State of eq. 36 for ``p`` parameters: ``theta``, ``P``, ``W`` (= 1/gamma), loss."""

    def __init__(self, p: int, lam: float, p0: float) -> None:
        self.p, self.lam, self.p0 = p, lam, p0
        self.theta = np.zeros(p)
        self.P = np.eye(p) * p0
        self.W = 1.0        # 1/gamma including the prior's unit weight
        self.Wd = 0.0       # weight of the data alone (eq. 26 started at gamma_1 = 1)
        self.V = 0.0
        self.count = 0
        self.scale = 1.0    # s^2 of the prior

    def run(self, phis: np.ndarray, ys: np.ndarray) -> None:
        """Eq. 36 for each row of ``phis`` (oldest first); commits only at the end."""
        lam = self.lam
        theta = self.theta.copy()
        P = self.P.copy()
        scale = self.scale
        if self.count == 0 and len(ys):
            s2 = float(phis[0] @ phis[0]) / self.p
            if s2 > 0.0:
                scale, P = s2, np.eye(self.p) * (self.p0 / s2)
        W, Wd, V = self.W, self.Wd, self.V
        outer = np.outer
        cap = WINDUP * self.p * self.p0 / scale
        count = self.count
        for phi, y in zip(phis, ys, strict=True):
            lw = lam * W                    # (1 - gamma_k) / gamma_k
            W = lw + 1.0
            Wd = lam * Wd + 1.0
            pphi = P @ phi
            den = max(float(phi @ pphi), 0.0) + lw    # P >= 0 up to rounding
            e = float(y - phi @ theta)
            theta += pphi * (e / den)                           # eq. 36a-b
            v = pphi * (1.0 / sqrt(den))
            P -= outer(v, v)                                    # exactly symmetric
            if lam == 1.0 or P.trace() < cap:     # no windup without excitation
                P *= W / lw                                     # eq. 36c
            V = lam * V + e * e * lw / den
            count += 1
            if count % PSD_EVERY == 0 and (fixed := psd_repaired(P)) is not None:
                P = fixed
        self.theta, self.P, self.W, self.Wd, self.V, self.scale = theta, P, W, Wd, V, scale
        self.count = count

    def ridge(self) -> float:
        """The prior's share of ``R_k`` (``lambda^k / (p0 W_k)``)."""
        return float(self.lam ** self.count) * self.scale / (self.p0 * self.W)

    def summary(self) -> dict[str, Any]:
        """theta, residual variance and the nominal parameter covariance ``s^2 S_k^-1``."""
        dof = self.Wd - self.p
        ev = np.linalg.eigvalsh(self.P)
        r_min = 1.0 / ev[-1] if ev[-1] > 0 else 0.0
        out: dict[str, Any] = {"theta": self.theta.copy()}
        out["well_conditioned"] = bool(r_min > 100.0 * self.ridge())
        s2 = self.V / dof if dof > 0 else None
        out["residual_variance"] = s2
        if s2 is not None:
            cov = s2 * self.P / self.W
            cov = 0.5 * (cov + cov.T)
            out["covariance"] = cov
            out["theta_std"] = np.sqrt(np.maximum(np.diag(cov), 0.0))
        return out

    def get_state(self) -> dict[str, Any]:
        return {"theta": self.theta.copy(), "P": self.P.copy(), "W": float(self.W),
                "Wd": float(self.Wd), "V": float(self.V), "count": int(self.count),
                "scale": float(self.scale)}

    def set_state(self, d: dict[str, Any]) -> None:
        self.theta = np.array(d["theta"], dtype=np.float64)
        self.P = np.array(d["P"], dtype=np.float64)
        self.W, self.Wd, self.V = float(d["W"]), float(d["Wd"]), float(d["V"])
        self.count = int(d["count"])
        self.scale = float(d["scale"])
