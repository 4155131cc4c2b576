"""Per-step scalars of the recursive Frisch scheme's three eigenvector trackers.

RFS paper (Linden, Vinsonneau and Burnham, "Gradient-based approaches for
recursive Frisch scheme identification"), eq. 39-41: the conjugate-gradient
coefficients, Rayleigh quotients and residual norm of each tracker, computed on
Python floats from one gather of its Gram entries (``_GIDX``), and where the
coefficients land in the step's (27, 9) matrix (``_CPOS``). Used by ``RFSCore``
(``_rfs``).
"""

from __future__ import annotations

from math import sqrt

import numpy as np

TINY = 1e-300

# Gram entries needed per tracker j (vectors: x=0, psi=1, r=2; blocks: plain 0, E 9, K 18)
_PAIRS = (("r", "r"), ("r", "kr"), ("x", "ex"), ("x", "epsi"), ("psi", "epsi"),
          ("x", "kx"), ("x", "kpsi"), ("psi", "kpsi"), ("ex", "kpsi"), ("epsi", "kpsi"),
          ("kx", "kpsi"), ("kpsi", "kpsi"), ("ex", "kx"), ("epsi", "kx"), ("kx", "kx"))
_COL = {"x": 0, "psi": 3, "r": 6, "ex": 9, "epsi": 12, "er": 15, "kx": 18, "kpsi": 21,
        "kr": 24}


def _gram_index() -> np.ndarray:
    out = []
    for j in range(3):
        for a, b in _PAIRS:
            out.append((_COL[a] + j) * 27 + _COL[b] + j)
    return np.array(out, dtype=np.intp)


def _coef_positions() -> np.ndarray:
    """Flat positions in the (27, 9) coefficient matrix written every step.

    Per tracker ``j``: new x = c0 x + c1 psi; new r = c2 ex + c3 epsi + c4 kx + c5 kpsi;
    new psi = c2 ex + c3 epsi + c4 kx + c5 kpsi + c6 psi; plus r -> r (c7, only used
    when a tracker must hold still).
    """
    pos = []
    for j in range(3):
        xo, po, ro = j, 3 + j, 6 + j     # output columns: new x, new psi, new r
        pos += [(_COL["x"] + j) * 9 + xo, (_COL["psi"] + j) * 9 + xo]
        for col in (ro, po):
            pos += [(_COL["ex"] + j) * 9 + col, (_COL["epsi"] + j) * 9 + col,
                    (_COL["kx"] + j) * 9 + col, (_COL["kpsi"] + j) * 9 + col]
        pos += [(_COL["psi"] + j) * 9 + po, (_COL["r"] + j) * 9 + ro]
    return np.array(pos, dtype=np.intp)


_GIDX = _gram_index()
_CPOS = _coef_positions()


def _exact_step(xkx: float, xkp: float, pkp: float, xex: float, xep: float, pep: float
                ) -> float | None:
    """Step minimising the Rayleigh quotient along ``psi`` (the quadratic of dR/dmu = 0)."""
    p2 = pkp * xep - xkp * pep
    p1 = pkp * xex - xkx * pep
    p0 = xkp * xex - xkx * xep
    if abs(p2) <= TINY:
        return -p0 / p1 if abs(p1) > TINY else None
    disc = p1 * p1 - 4.0 * p2 * p0
    if disc < 0.0:
        return None
    sq = sqrt(disc)
    best, best_r = None, None
    for m in ((-p1 + sq) / (2.0 * p2), (-p1 - sq) / (2.0 * p2)):
        d = xex + 2.0 * m * xep + m * m * pep
        if d > TINY:
            r = (xkx + 2.0 * m * xkp + m * m * pkp) / d
            if best_r is None or r < best_r:
                best, best_r = m, r
    return best


def _cg_scalars(gl: list[float], exact: bool
                ) -> tuple[list[float], list[float], float, float, bool]:
    """Scalars of eq. 39-41 for the three trackers from their Gram entries.

    Returns the 33 coefficients (see :func:`_coef_positions`), the three
    Rayleigh quotients (39c), ``rho = ||r||^2`` and ``||K xbar||^2`` of the
    sigma_y tracker, and whether a tracker had to hold still.
    """
    vals: list[float] = []
    sig: list[float] = []
    rho = kk2 = 0.0
    bad = False
    for j in range(3):
        (rr, rkr, xex, xep, pep, xkx, xkp, pkp, exkp, epkp, kxkp, kpkp, exkx, epkx,
         kxkx) = gl[15 * j:15 * (j + 1)]
        mu = rr / rkr if rkr > TINY else 0.0                               # eq. 41
        if exact:
            m_ex = _exact_step(xkx, xkp, pkp, xex, xep, pep)
            if m_ex is not None:
                mu = m_ex
        nrm2 = xex + 2.0 * mu * xep + mu * mu * pep                        # (x^T E x), 39b
        if not nrm2 > TINY:
            bad = True
            vals += [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0]
            sig.append(xkx / xex if xex > TINY else 0.0)
            continue
        inv_s = 1.0 / sqrt(nrm2)
        s_j = (xkx + 2.0 * mu * xkp + mu * mu * pkp) / nrm2                # eq. 39c
        kk = kxkx + 2.0 * mu * kxkp + mu * mu * kpkp
        if j == 2:
            ck = exkx + mu * (exkp + epkx) + mu * mu * epkp
            rho = max((s_j * s_j * nrm2 - 2.0 * s_j * ck + kk) / nrm2, 0.0)   # ||r_k||^2
            kk2 = kk / nrm2
        rkp = (s_j * (exkp + mu * epkp) - (kxkp + mu * kpkp)) * inv_s     # r_k^T K psi_{k-1}
        q = -rkp / pkp if pkp > TINY else 0.0                              # eq. 40b
        c2, c3, c4, c5 = s_j * inv_s, s_j * mu * inv_s, -inv_s, -mu * inv_s   # eq. 40a
        vals += [inv_s, mu * inv_s, c2, c3, c4, c5, c2, c3, c4, c5, q, 0.0]   # 39a-b, 40c
        sig.append(s_j)
    return vals, sig, rho, kk2, bad
