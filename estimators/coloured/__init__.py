"""Frisch scheme for coloured output noise: kinds ``frisch-coloured`` and ``rfs-coloured``.

Reference: J. G. Linden and K. J. Burnham, "A recursive Frisch scheme algorithm
for coloured output noise", ICINCO 2008 (``papers/rfs-coloured-output-noise.txt``),
after T. Söderström, "Extending the Frisch scheme for errors-in-variables
identification to correlated output noise", IJACSP 22(1), 2008.

Model (eq. 1-3): ``A(q^-1) y0 = B(q^-1) u0``, ``u = u0 + u~`` with white ``u~`` of
variance ``sigma_u`` (A5a), ``y = y0 + y~`` with coloured ``y~`` of unknown
auto-covariances ``r(0), r(1), ...`` (A5b). Rows are ``[u_i, y_i]``.

* ``frisch-coloured`` -- the offline two-step scheme of §3.2 evaluated on the
  recursively updated covariances (eq. 44-45): Step 1 minimises ``V_k``
  (eq. 33-36) over ``0 <= sigma_u <= sigma_u_max`` (eq. 47), ``theta`` by eq. (34);
  Step 2 gives ``rho_y = [r(0) .. r(na)]`` from eq. (37-43).
* ``rfs-coloured`` -- the recursive scheme of §4: one Newton step on ``sigma_u``
  per sample (eq. 46, Appendices A-B), bias-compensated recursive IV for
  ``theta`` (eq. 48-57), one Newton step on ``alpha`` per sample (eq. 58-60,
  Appendix C), projections of Remark 1 (eq. 47) and eq. (63).

Both report whether the data identify ``sigma_u`` (see :func:`identifiability`):
with a white input and ``na = nb = 1`` Step 1 only fixes ``b_1 (var u - sigma_u)``,
and the estimate then says ``identifiable: false`` and withholds ``theta``,
``sigma_u`` and ``rho_y``.

The code is private: ``_example`` (the paper's simulated example, eq. 61-62),
``_base`` (config and the shared covariance bookkeeping), ``_frisch`` and ``_rfs``
(the two kinds), on top of ``_linalg`` (small-matrix helpers), ``_moments``
(notation, the layout of ``z``, covariance sums and blocks, eq. 7, 17-31, 44-45),
``_step1`` (eq. 32-36, 47, Appendices A-B, the identifiability test on eq. 29)
and ``_step2`` (eq. 37-43, 63).

>>> import numpy as np
>>> from frisch.estimators import coloured
>>> est = coloured.FrischColoured(na=1, nb=1, l=2)
>>> est.update(coloured.coloured_rows(5000, np.random.default_rng(0)))
>>> out = est.estimate()
>>> out["identifiable"], [round(v, 1) for v in out["theta"]]   # a1 = -0.8, b1 = 2 (eq. 61)
(True, [-0.8, 2.0])
"""

from __future__ import annotations

from .._registry import register
from ._base import ColouredConfig
from ._example import (
    EXAMPLE_A,
    EXAMPLE_B,
    EXAMPLE_INPUT_POLE,
    EXAMPLE_NOISE_POLE,
    EXAMPLE_SIGMA_U,
    coloured_rows,
    example_system,
    true_rho,
)
from ._frisch import FrischColoured, solve_offline
from ._moments import Blocks, Layout, accumulate, blocks
from ._rfs import RfsColoured
from ._step1 import identifiability, sigma_max, step1_offline, v_eval
from ._step2 import alpha_interval, feasible, step2_affine, step2_offline, varsigma

register(FrischColoured)
register(RfsColoured)


def bench_cases(quick: bool = False) -> list:
    """This family's ``frisch bench`` cases (:class:`frisch.estimators.bench.Case`)."""
    from ._bench import cases  # imported on demand: the benchmarks are not the product

    return cases(quick)

__all__ = [
    "bench_cases",
    "EXAMPLE_A",
    "EXAMPLE_B",
    "EXAMPLE_INPUT_POLE",
    "EXAMPLE_NOISE_POLE",
    "EXAMPLE_SIGMA_U",
    "Blocks",
    "ColouredConfig",
    "FrischColoured",
    "Layout",
    "RfsColoured",
    "accumulate",
    "alpha_interval",
    "blocks",
    "coloured_rows",
    "example_system",
    "feasible",
    "identifiability",
    "sigma_max",
    "solve_offline",
    "step1_offline",
    "step2_affine",
    "step2_offline",
    "true_rho",
    "v_eval",
    "varsigma",
]
