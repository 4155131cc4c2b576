"""Dynamic EIV estimators, white noise: ``rls``, ``frisch-dynamic``, ``rafs``, ``rfs``.

Papers: Linden, Vinsonneau and Burnham, "Gradient-based approaches for
recursive Frisch scheme identification" (the RFS paper, all of it including
Appendix A) and Guidorzi, Diversi and Soverini, "Some issues on
errors-in-variables identification", Part II.

System (RFS paper eq. 1-3): ``A(q^-1) y0 = B(q^-1) u0`` with ``A = 1 + a1 q^-1 +
... + a_na q^-na`` and ``B = b1 q^-1 + ... + b_nb q^-nb`` (``nb <= na``, A3),
measured ``u = u0 + u~``, ``y = y0 + y~`` with white, mutually uncorrelated
noises of variances ``sigma_u``, ``sigma_y`` (A5-A6). Rows are ``[u, y]`` (one
per time step); with ``n_inputs = m > 1`` (Part II, "Multivariable Frisch
identification", MISO) rows are ``[u1 .. um, y]``, ``B`` is one polynomial of
degree ``nb`` per input and every input has its own noise variance.

Every estimate carries ``theta = [a1 .. a_na, b1 .. b_nb]`` (MISO: the ``b`` of
input 1, then input 2, ...).

Kinds
-----
``rls``             normalised-gain RLS, eq. 36 with the forgetting of eq. 24-26
                    (the biased baseline), :mod:`estimators.dyn_rls`.
``frisch-dynamic``  offline dynamic Frisch scheme on the session's covariances
                    (eq. 25-26), solved on request, :mod:`estimators.dyn_frisch`.
``rafs``            the repeatedly applied Frisch scheme (section 4.1): the same
                    solution every ``solve_every`` samples.
``rfs``             the gradient-based recursive Frisch scheme (sections 4.2-4.4,
                    Appendix A), :mod:`estimators.dyn_rfs`.

``arx_rows`` simulates the paper's example (eq. 51) or any other such system.

Modules
-------
This module holds no code of its own: importing it registers the four kinds,
and it re-exports the public names of

:mod:`estimators.dyn_system`           ``arx_rows``, ``default_system`` and the
                                       ``PAPER_*`` constants of eq. 51
:mod:`estimators.dyn_kinds_frisch`     ``frisch-dynamic``, ``rafs`` and their configs
:mod:`estimators.dyn_kinds_recursive`  ``rls``, ``rfs`` and their configs

The config checks and the example mixin the kinds share are in
:mod:`estimators.dyn_kinds_common`.
"""

from __future__ import annotations

from .dyn_kinds_frisch import FrischDynamic, FrischDynamicConfig, Rafs, RafsConfig
from .dyn_kinds_recursive import RFS, RLS, RfsConfig, RLSConfig
from .dyn_system import (
    PAPER_A,
    PAPER_B,
    PAPER_SIGMA_U,
    PAPER_SIGMA_Y,
    arx_rows,
    default_system,
)

__all__ = [
    "FrischDynamic",
    "FrischDynamicConfig",
    "PAPER_A",
    "PAPER_B",
    "PAPER_SIGMA_U",
    "PAPER_SIGMA_Y",
    "RFS",
    "RLS",
    "RLSConfig",
    "Rafs",
    "RafsConfig",
    "RfsConfig",
    "arx_rows",
    "default_system",
]
