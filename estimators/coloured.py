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

Both report whether the data identify ``sigma_u`` (see
:func:`estimators.col_core.identifiability`): with a white input and
``na = nb = 1`` Step 1 only fixes ``b_1 (var u - sigma_u)``, and the estimate then
says ``identifiable: false`` and withholds ``theta``, ``sigma_u`` and ``rho_y``.

This module is the family's entry point (importing it registers both kinds) and
gathers the names; the code lives in :mod:`estimators.col_example` (the paper's
simulated example, eq. 61-62), :mod:`estimators.col_base` (config and the shared
covariance bookkeeping), :mod:`estimators.col_frisch` and
:mod:`estimators.col_rfs` (the two kinds), on top of :mod:`estimators.col_core`.
"""

from __future__ import annotations

from .col_base import _INVALID, ColouredConfig, _check_magnitude, _ColouredBase  # noqa: F401
from .col_example import (  # noqa: F401
    _BURN_IN,
    EXAMPLE_A,
    EXAMPLE_B,
    EXAMPLE_INPUT_POLE,
    EXAMPLE_NOISE_POLE,
    EXAMPLE_SIGMA_U,
    coloured_rows,
    example_system,
    true_rho,
)
from .col_frisch import FrischColoured, solve_offline  # noqa: F401
from .col_rfs import RfsColoured, _clip_inside, _RfsVars  # noqa: F401

__all__ = ["FrischColoured", "RfsColoured", "coloured_rows", "example_system", "true_rho"]
