"""The recursive dynamic kinds ``rls`` and ``rfs``, with their configs.

``rls`` is normalised-gain recursive least squares (RFS paper eq. 36 with the
forgetting of eq. 24-26), the biased baseline, on the core of
``_rls``; ``rfs`` the gradient-based recursive Frisch scheme
(RFS paper sections 4.2-4.4, Appendix A) on the core of
``_rfs``.

:mod:`frisch.estimators.dynamic` names and registers the kinds.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .._base import Config, Estimator
from .._validate import check_choice, check_float, check_int, check_rows
from ._kinds_common import _ORDER_ERRORS, _ArxExample, _check_orders, _check_zeta, _not_ready
from ._moments import Layout
from ._rfs import RFSCore
from ._rls import RLSCore

#: the largest prior scale p0: P_0 = p0 / s^2 I enters eq. 36's products with the
#: squared regressors, which overflow beyond it
MAX_P0 = 1e12


@dataclasses.dataclass
class RLSConfig(Config):
    na: int = dataclasses.field(metadata={"doc": "order of A(q^-1) (eq. 2a)"})
    nb: int = dataclasses.field(metadata={"doc": "order of B(q^-1), nb <= na (eq. 2b, A3)"})
    n_inputs: int = dataclasses.field(default=1, metadata={"doc": "number of inputs m (MISO)"})
    forgetting: float = dataclasses.field(
        default=1.0, metadata={"doc": "forgetting factor lambda, 0 < lambda <= 1 (eq. 24-26)"})
    p0: float = dataclasses.field(
        default=1e4, metadata={"doc": "initial P = (p0/s^2) I, s^2 the mean square of the "
                                      "first regressor, with one prior sample of weight: a "
                                      "relative ridge of 1/p0"})

    def validate(self) -> None:
        _check_orders(self)
        self.p0 = check_float("p0", self.p0, lo=0.0, lo_open=True, hi=MAX_P0)


class RLS(_ArxExample, Estimator):
    """Normalised-gain recursive least squares (RFS paper eq. 36, forgetting eq. 24-26).

    The biased baseline: with noisy inputs and outputs ``theta`` converges to the
    LS limit of eq. 32, not to the true parameters. Serves ``theta`` and the
    nominal parameter covariance ``s^2 (sum beta phi phi^T)^-1``.
    """

    kind = "rls"
    #: eq. 36 subtracts the outer product of ``P phi`` from ``P``: a row that outweighs the
    #: others by more than ~1e10 leaves P indefinite, and forgetting (eq. 24-26) then
    #: grows the negative part to NaN (measured: 1e20 breaks P for good; 1e10 is forgotten)
    max_abs = 1e10
    ConfigClass = RLSConfig
    row_recursive = True
    columns = "u, y (one row per time step; MISO: u1..um, y)"
    invalid_configs = _ORDER_ERRORS + [({"p0": 0.0}, "p0"), ({"p0": -1.0}, "p0")]

    @property
    def width(self) -> int:
        return self.config.n_inputs + 1

    def _init_state(self) -> None:
        c = self.config
        self.layout = Layout(c.na, c.nb, c.n_inputs, c.na)
        self.idx, self.sign = self.layout.phibar()
        self.core = RLSCore(c.na + c.n_inputs * c.nb, c.forgetting, c.p0)
        self.hist = np.zeros((0, self.width))

    def _update(self, x: np.ndarray) -> None:
        raw = np.concatenate([self.hist, x]) if self.hist.size else x
        wins = self.layout.windows(raw)
        if wins.shape[0]:                    # RLSCore.run commits only at its end
            phibar = wins[:, self.idx] * self.sign
            self.core.run(np.ascontiguousarray(phibar[:, 1:]), wins[:, 0].copy())
        self.hist = np.array(raw[-self.layout.L:])

    def _estimate(self) -> dict[str, Any]:
        c = self.config
        p = self.core.p
        need = c.na + p + 1
        if self.core.count < p + 1:
            return _not_ready(f"needs at least {need} rows for na={c.na}, nb={c.nb}"
                              f" (one more regressor than parameters); has {self.samples}",
                              keys=("theta",), regressors=int(self.core.count))
        s = self.core.summary()
        out: dict[str, Any] = {
            "ready": True,
            "theta": s["theta"].tolist(),
            "residual_variance": s["residual_variance"],
            "covariance": s["covariance"].tolist() if "covariance" in s else None,
            "theta_std": s["theta_std"].tolist() if "theta_std" in s else None,
            "regressors": int(self.core.count),
            "weight": float(self.core.Wd),
        }
        if not s["well_conditioned"]:
            out["ready"] = False
            out["reason"] = ("regressor covariance singular (constant or not persistently "
                             "exciting input?): theta is the prior's ridge solution")
            out["flags"] = ["singular_covariance"]
        return out

    def _get_state(self) -> dict[str, Any]:
        return {"core": self.core.get_state(), "hist": self.hist.copy()}

    def _set_state(self, data: dict[str, Any]) -> None:
        self.core.set_state(data["core"])
        self.hist = np.array(data["hist"], dtype=np.float64).reshape(-1, self.width)


@dataclasses.dataclass
class RfsConfig(Config):
    na: int = dataclasses.field(metadata={"doc": "order of A(q^-1) (eq. 2a)"})
    nb: int = dataclasses.field(metadata={"doc": "order of B(q^-1), nb <= na (eq. 2b, A3)"})
    n_zeta: int | None = dataclasses.field(
        default=None, metadata={"doc": "instruments (eq. 21), >= na+nb+1; default na+nb+1"})
    forgetting: float = dataclasses.field(
        default=1.0, metadata={"doc": "forgetting factor lambda, 0 < lambda <= 1 (eq. 24-26)"})
    mu_u: float = dataclasses.field(
        default=0.05, metadata={"doc": "step size mu^u of the sigma_u gradient step (eq. 43); "
                                       "with step_rule=normalised a fraction of the "
                                       "Gauss-Newton step, with constant the paper's mu^u"})
    step_rule: str = dataclasses.field(
        default="normalised", metadata={"doc": "normalised: mu_k = mu_u / J'' (Gauss-Newton "
                                               "curvature, scale free); constant: mu_k = mu_u "
                                               "(the paper's choice, problem dependent)"})
    sigma_u0: float | None = dataclasses.field(
        default=None, metadata={"doc": "initial sigma_u; default: the offline Yule-Walker "
                                       "Frisch solution at initialisation"})
    n_init: int | None = dataclasses.field(
        default=None, metadata={"doc": "regressors accumulated before the recursion starts "
                                       "(Appendix A steps 2-4); default max(4(na+nb+1), 20)"})
    p0: float = dataclasses.field(
        default=1e4, metadata={"doc": "RLS initial P = (p0/s^2) I (eq. 36), as rls"})
    reinit_tol: float = dataclasses.field(
        default=0.1, metadata={"doc": "Remark 4: re-initialise the sigma_y tracker when "
                                       "rho_k / ||K xbar||^2 exceeds this"})
    cg_step: str = dataclasses.field(
        default="exact", metadata={"doc": "step size of the CG eigenvalue tracker: exact "
                                          "(Rayleigh-quotient line search) or paper (eq. 41)"})
    cg_iterations: int = dataclasses.field(
        default=1, metadata={"doc": "CG iterations (eq. 39-41) per sample; fixed work"})
    sigma_u_bound: float | None = dataclasses.field(
        default=None, metadata={"doc": "a-priori upper bound on sigma_u for the projection "
                                       "(Remark 6); default: eq. 50a tracked from the data"})
    sigma_y_bound: float | None = dataclasses.field(
        default=None, metadata={"doc": "a-priori upper bound on sigma_y (Remark 6); default: "
                                       "eq. 50b tracked from the data"})

    def validate(self) -> None:
        _check_orders(self, inputs=False)
        _check_zeta(self)
        self.mu_u = check_float("mu_u", self.mu_u, lo=0.0)
        self.step_rule = check_choice("step_rule", self.step_rule, ("normalised", "constant"))
        if self.sigma_u0 is not None:
            self.sigma_u0 = check_float("sigma_u0", self.sigma_u0, lo=0.0)
        if self.n_init is None:
            self.n_init = max(4 * (self.na + self.nb + 1), 20)
        self.n_init = check_int("n_init", self.n_init, lo=self.na + self.nb + 2)
        self.p0 = check_float("p0", self.p0, lo=0.0, lo_open=True, hi=MAX_P0)
        self.reinit_tol = check_float("reinit_tol", self.reinit_tol, lo=0.0, lo_open=True)
        self.cg_step = check_choice("cg_step", self.cg_step, ("exact", "paper"))
        self.cg_iterations = check_int("cg_iterations", self.cg_iterations, lo=1, hi=16)
        for name in ("sigma_u_bound", "sigma_y_bound"):
            if getattr(self, name) is not None:
                setattr(self, name, check_float(name, getattr(self, name), lo=0.0,
                                                lo_open=True))


class RFS(_ArxExample, Estimator):
    """Gradient-based recursive Frisch scheme (RFS paper sections 4.2-4.4, Appendix A).

    Bias-compensated RLS (eq. 34-36), conjugate-gradient tracking of
    ``sigma_y = lambda_min(A_k)`` (eq. 37-42), steepest descent on ``sigma_u``
    (eq. 43-48), projection (Remark 6, eq. 49-50), oscillation detection and
    re-initialisation (Remark 4). Fixed O(n^2) work per sample, no
    eigen-decomposition or inverse after the initialisation.
    """

    kind = "rfs"
    #: the pencils' Gram matrices (eq. 39-41) hold fourth powers of a row and the
    #: tracked eigenvectors lose every digit once one row outweighs the others by
    #: ~1e20 in the covariance (measured: a row of 1e12 among unit rows leaves
    #: theta NaN for good; 1e10 is digested and forgotten)
    max_abs = 1e10
    preload = ("scipy.optimize", "scipy.linalg.blas")
    ConfigClass = RfsConfig
    row_recursive = True
    columns = "u, y (one row per time step)"
    invalid_configs = [c for c in _ORDER_ERRORS if "n_inputs" not in c[0]] + [
        ({"n_zeta": 4}, "n_zeta"),
        ({"mu_u": -0.1}, "mu_u"),
        ({"sigma_u0": -1.0}, "sigma_u0"),
        ({"n_init": 3}, "n_init"),
        ({"p0": 0.0}, "p0"),
        ({"reinit_tol": 0.0}, "reinit_tol"),
        ({"sigma_u_bound": 0.0}, "sigma_u_bound"),
        ({"sigma_y_bound": -2.0}, "sigma_y_bound"),
        ({"cg_step": "newton"}, "cg_step"),
        ({"cg_iterations": 0}, "cg_iterations"),
        ({"step_rule": "adam"}, "step_rule"),
    ]

    @property
    def width(self) -> int:
        return 2

    def _init_state(self) -> None:
        c = self.config
        self.layout = Layout(c.na, c.nb, 1, c.nb + c.n_zeta)
        idx, sign = self.layout.phibar()
        zidx = self.layout.zeta(c.n_zeta)
        self.gather = np.r_[idx, zidx]
        self.gsign = np.r_[sign, np.ones(zidx.size)]
        self.core = RFSCore(c.na, c.nb, c.n_zeta, c.forgetting, c.mu_u, c.sigma_u0, c.n_init,
                            c.p0, c.reinit_tol, c.sigma_u_bound, c.sigma_y_bound,
                            c.cg_step, c.cg_iterations, c.step_rule)
        self.hist = np.zeros((0, 2))

    def regressors(self, x: np.ndarray) -> np.ndarray:
        """Stacked ``[phibar_k, zeta_k]`` (eq. 6d, 21) of the complete windows in ``x``."""
        raw = np.concatenate([self.hist, x]) if self.hist.size else x
        wins = self.layout.windows(raw)
        return np.ascontiguousarray(wins[:, self.gather] * self.gsign)

    def _update(self, x: np.ndarray, sigma_u: np.ndarray | None = None) -> None:
        raw = np.concatenate([self.hist, x]) if self.hist.size else x
        regs = self.regressors(x)
        if regs.shape[0]:
            saved = self.core.get_state()
            try:
                if sigma_u is not None:
                    sigma_u = np.asarray(sigma_u, dtype=np.float64)[-regs.shape[0]:]
                self.core.run(regs, sigma_u)
            except BaseException:
                self.core.set_state(saved)
                raise
        self.hist = np.array(raw[-self.layout.L:])

    def update_with_sigma_u(self, rows: Any, sigma_u: Any) -> None:
        """Like ``update`` but with ``sigma_u`` given per row instead of eq. 43-48.

        The RFS paper's section 5 experiment: the recursion uses the exact
        scheme's input noise variance, so the ``sigma_y`` gap measures the
        accuracy of the eigenvalue tracking alone.
        """
        x = check_rows(rows, self.width)
        su = np.asarray(sigma_u, dtype=np.float64).reshape(-1)
        if su.shape[0] != x.shape[0] or not np.isfinite(su).all():
            raise ValueError("sigma_u needs one finite value per row")
        self._update(x, su)
        self.samples += x.shape[0]

    def _estimate(self) -> dict[str, Any]:
        c = self.config
        core = self.core
        need = self.layout.L + c.n_init
        if not core.ready:
            if core.init_failures:
                return _not_ready("covariance singular: Sigma_phibar is not positive definite "
                                  "(constant or not persistently exciting input?)",
                                  ["singular_covariance"], regressors=int(core.count))
            return _not_ready(f"initialising: needs {need} rows (na={c.na}, nb={c.nb}, "
                              f"n_zeta={c.n_zeta}, n_init={c.n_init}); has {self.samples}",
                              regressors=int(core.count))
        out: dict[str, Any] = {
            "ready": True,
            "theta": core.theta.tolist(),
            "sigma_y": float(core.sy),
            "sigma_u": float(core.su),
            "sigma_u_max": float(core.sig[0]),
            "sigma_y_max": float(core.sig[1]),
            "theta_ls": core.theta_ls.tolist(),
            "cost": float(core.cost),
            "gradient": float(core.grad),
            "rho": float(core.rho),
            "rho_rel": float(core.rho_rel),
            "reinits": int(core.reinits),
            "projections": int(core.projections),
            "regressors": int(core.count),
        }
        flags = []
        if core.degenerate:
            flags.append(f"degenerate_steps:{core.degenerate}")
        if core.init_failures:
            flags.append(f"init_retries:{core.init_failures}")
        if flags:
            out["flags"] = flags
        return out

    def _get_state(self) -> dict[str, Any]:
        return {"core": self.core.get_state(), "hist": self.hist.copy()}

    def _set_state(self, data: dict[str, Any]) -> None:
        self.core.set_state(data["core"])
        self.hist = np.array(data["hist"], dtype=np.float64).reshape(-1, 2)
