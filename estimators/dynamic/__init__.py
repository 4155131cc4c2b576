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
                    (the biased baseline), ``_rls``.
``frisch-dynamic``  offline dynamic Frisch scheme on the session's covariances
                    (eq. 25-26), solved on request, ``_frisch``.
``rafs``            the repeatedly applied Frisch scheme (section 4.1): the same
                    solution every ``solve_every`` samples.
``rfs``             the gradient-based recursive Frisch scheme (sections 4.2-4.4,
                    Appendix A), ``_rfs``.

``arx_rows`` simulates the paper's example (eq. 51) or any other such system.

Public names: the kinds and their configs, ``arx_rows``, ``default_system``
and the ``PAPER_*`` constants of eq. 51, and the pieces the kinds are built
from -- ``Layout`` and ``WindowMoments`` (windowed lag moments, eq. 24-26),
``window_lags``, ``Blocks`` and ``extract_blocks`` (the covariance sub-blocks
the criteria read), ``FrischProblem`` and ``solve_blocks`` (the dynamic Frisch
scheme and its criteria, section 3), ``yw_gradient`` and ``yw_path`` (the
Yule-Walker references, RFS eq. 44-47).

The code is private: ``_system``, ``_kinds_frisch`` (``frisch-dynamic``,
``rafs``), ``_kinds_recursive`` (``rls``, ``rfs``), ``_kinds_common`` (config
checks and the example mixin), ``_rls``, ``_rfs``, ``_frisch``, ``_blocks``,
``_moments`` and ``_yule_walker``.

>>> import numpy as np
>>> from frisch.estimators import dynamic
>>> rows = dynamic.arx_rows(3000, np.random.default_rng(0))
>>> est = dynamic.RLS(na=2, nb=2)
>>> est.update(rows)
>>> len(est.estimate()["theta"])
4
"""

from __future__ import annotations

from .._registry import register
from ._blocks import Blocks, extract_blocks, window_lags
from ._frisch import CRITERIA, FrischProblem
from ._kinds_frisch import FrischDynamic, FrischDynamicConfig, Rafs, RafsConfig, solve_blocks
from ._kinds_recursive import RFS, RLS, RfsConfig, RLSConfig
from ._moments import Layout, WindowMoments
from ._system import (
    PAPER_A,
    PAPER_B,
    PAPER_SIGMA_U,
    PAPER_SIGMA_Y,
    arx_rows,
    default_system,
)
from ._yule_walker import yw_gradient, yw_path

for _cls in (RLS, FrischDynamic, Rafs, RFS):
    register(_cls)


def bench_cases(quick: bool = False) -> list:
    """This family's ``frisch bench`` cases (:class:`frisch.estimators.bench.Case`)."""
    from ._bench import cases  # imported on demand: the benchmarks are not the product

    return cases(quick)

__all__ = [
    "bench_cases",
    "CRITERIA",
    "Blocks",
    "FrischProblem",
    "Layout",
    "WindowMoments",
    "extract_blocks",
    "solve_blocks",
    "window_lags",
    "yw_gradient",
    "yw_path",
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
