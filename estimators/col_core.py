"""Covariance bookkeeping and the two steps of the coloured-output-noise Frisch scheme.

Pure functions shared by :mod:`estimators.coloured` (kinds ``frisch-coloured``
and ``rfs-coloured``). Reference: J. G. Linden and K. J. Burnham, "A recursive
Frisch scheme algorithm for coloured output noise", ICINCO 2008 (``papers/
rfs-coloured-output-noise.txt``), which builds on Söderström (2008).

This module only gathers the names; the code lives in

* :mod:`estimators.col_linalg` -- closed-form small-matrix helpers;
* :mod:`estimators.col_moments` -- notation, the layout of the stacked regressor
  ``z``, the weighted covariance sums and their blocks (eq. 7, 17-31, 44-45);
* :mod:`estimators.col_step1` -- Step 1: ``sigma_u_max`` (eq. 47), ``V_k`` and its
  derivatives (eq. 32-36, Appendices A-B), the offline minimisation (eq. 35) and
  the identifiability test on the Step 1 equations (eq. 29);
* :mod:`estimators.col_step2` -- Step 2: the affine family of ``rho_y``
  (eq. 37-40), ``varsigma`` (eq. 41), the feasible set (eq. 63) and the offline
  root of ``J_k`` (eq. 42-43).
"""

from __future__ import annotations

from .col_linalg import (  # noqa: F401 - the _-prefixed helpers stay importable here
    _chol,
    _inv,
    _is_pd,
    _lmax,
    _lmin,
    _solve,
    well_conditioned,
)
from .col_moments import MAX_ABS, Blocks, Layout, accumulate, blocks
from .col_step1 import (
    SIGMA_GRID,
    Ident,
    Step1,
    VEval,
    identifiability,
    sigma_max,
    step1_offline,
    v_eval,
)
from .col_step2 import (  # noqa: F401 - the _-prefixed helpers stay importable here
    ALPHA_GRID,
    Affine,
    Step2,
    _gen_interval,
    _interval_from,
    alpha_interval,
    feasible,
    schur_y,
    step2_affine,
    step2_offline,
    varsigma,
)

__all__ = [
    "ALPHA_GRID",
    "MAX_ABS",
    "SIGMA_GRID",
    "Affine",
    "Blocks",
    "Ident",
    "Layout",
    "Step1",
    "Step2",
    "VEval",
    "accumulate",
    "alpha_interval",
    "blocks",
    "feasible",
    "identifiability",
    "schur_y",
    "sigma_max",
    "step1_offline",
    "step2_affine",
    "step2_offline",
    "v_eval",
    "varsigma",
    "well_conditioned",
]
