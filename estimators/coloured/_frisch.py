"""Kind ``frisch-coloured``: the offline two-step scheme (Linden & Burnham 2008, §3.2).

Evaluated on the recursively updated covariances (eq. 44-45): Step 1 minimises
``V_k`` (eq. 33-36) over ``0 <= sigma_u <= sigma_u_max`` (eq. 47), ``theta`` by
eq. (34); Step 2 gives ``rho_y = [r(0) .. r(na)]`` from eq. (37-43). The
mathematics is in ``_moments``, ``_step1`` and ``_step2``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._base import _ColouredBase
from ._moments import MAX_ABS, Layout, accumulate, blocks
from ._step1 import identifiability, sigma_max, step1_offline
from ._step2 import step2_offline


class FrischColoured(_ColouredBase):
    """Offline two-step Frisch scheme for coloured output noise (Linden & Burnham 2008, §3.2).

    ``update`` only accumulates the covariances of eq. (44) (``O(n^2)`` per row);
    ``estimate`` solves Step 1 (eq. 33-36, global grid + Brent on ``V'``) and
    Step 2 (eq. 37-43) on the current covariances.
    """

    kind = "frisch-coloured"
    max_abs = MAX_ABS
    preload = ("scipy.optimize",)
    row_recursive = True

    def _update(self, x: np.ndarray) -> None:
        z = self._lay.regressors(self.hist, x)
        S, W, W2 = accumulate(self.S, self.W, self.W2, z, self.config.forgetting)
        hist = self._new_hist(x)
        self.S, self.W, self.W2, self.hist = S, W, W2, hist
        self.count += z.shape[0]

    def _estimate(self) -> dict[str, Any]:
        try:
            return solve_offline(self.S, self.W, self.W2, self.count, self._lay, self._jbar,
                                 self.config.identifiability_ratio, self.min_regressors)
        except np.linalg.LinAlgError as exc:  # pragma: no cover - numerically degenerate
            return self._not_ready(f"numerical failure in the two-step solve: {exc}")

    def _get_state(self) -> dict[str, Any]:
        return self._base_state()

    def _set_state(self, data: dict[str, Any]) -> None:
        self._set_base_state(data)


def solve_offline(S: np.ndarray, W: float, W2: float, count: int, lay: Layout,
                  jbar: np.ndarray, ratio: float, min_regressors: int) -> dict[str, Any]:
    """The offline two-step estimate of §3.2 from weighted sums ``S, W, W2``."""
    base = {"regressors": int(count), "theta": None, "sigma_u": None, "rho_y": None,
            "identifiable": False}
    if count < min_regressors or W <= 0:
        reason = f"need {min_regressors} complete regressors, have {count}"
        return {**base, "ready": False, "reason": reason, "identifiability_reason": reason}
    bl = blocks(S, W, lay)
    smax = sigma_max(bl)
    if smax is None or smax <= 0.0:
        reason = "no admissible sigma_u (eq. 47): sigma_u_max <= 0 or Sigma_phi_bar_y singular"
        return {**base, "ready": False, "reason": reason, "identifiability_reason": reason}
    st1 = step1_offline(bl, smax, jbar)
    if st1 is None:
        reason = "Step 1 has no solution: G_k (eq. 32) is rank deficient"
        return {**base, "ready": False, "reason": reason, "identifiability_reason": reason,
                "sigma_u_max": smax}
    n_eff = W * W / W2
    idf = identifiability(bl, st1.theta, st1.sigma, smax, n_eff, ratio, jbar)
    flags: list[str] = []
    if st1.at_bound:
        flags.append("sigma_u_at_bound")
    xi2 = float(bl.xi @ bl.xi)
    out: dict[str, Any] = {
        **base,
        "ready": True,
        "identifiable": idf.identifiable,
        "identifiability_reason": idf.reason,
        "V_k": st1.V,
        "V_rel": st1.V / xi2 if xi2 > 0 else None,
        "sigma_u_max": smax,
        "se_sigma_u": idf.se_sigma,
        "se_theta": idf.se_theta,
        "instrument_cond": idf.cond,
        "n_eff": n_eff,
        "J_k": None,
        "alpha": None,
    }
    if not idf.identifiable:
        flags.append("not_identifiable")
        out["flags"] = flags
        return out
    st2 = step2_offline(bl, st1.theta, st1.sigma)
    flags += st2.flags
    out.update({"theta": st1.theta, "sigma_u": st1.sigma, "rho_y": st2.rho,
                "J_k": st2.J, "alpha": st2.alpha, "flags": flags})
    return out
