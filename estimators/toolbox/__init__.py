"""The Frisch-scheme toolbox of Guidorzi, Diversi and Soverini, "Some issues on
errors-in-variables identification" (Parts I and III): four kinds on lagged
covariances.

* ``frisch-pair`` -- Criterion 1: the Frisch solution from two independent
  covariance matrices (Part I, Definition 4, Theorems 9-10, Remarks 2-4),
  :class:`FrischPair`, :func:`solve_pair`, the ``TABLE1_*`` example;
* ``noisy-ar`` -- an AR(n) process observed in white noise (Part III, eq. 12-17),
  :class:`NoisyAR`, :func:`solve_noisy_ar`, :func:`ar_variance`,
  :func:`default_alpha`, :func:`simulate_ar`;
* ``blind-fir`` -- blind identification of a two-channel FIR system (Part III,
  eq. 1-11), :class:`BlindFIR`, :func:`solve_blind_fir`,
  :func:`normalize_channels`, :func:`channel_error`, :func:`simulate_channels`;
* ``eiv-filter`` -- EIV interpolation and filtering for a known model
  (Part III, eq. 18-35), :class:`EIVFilter`, :func:`interpolate`,
  :func:`g_matrix`, :func:`steady_interpolation_variances`,
  :func:`simulate_noise_free`, the ``EXAMPLE1`` system.

Each ``solve`` is exported under its family's name (``solve_pair``, ...).
The code is private: ``_pair``, ``_noisy_ar``, ``_blind_fir``, ``_eiv_filter`` (with
``_interpolation``),
and ``_lagcov`` (lagged regressors and their outer-product sums, shared by the
first three).

>>> import numpy as np
>>> from frisch.estimators import toolbox
>>> est = toolbox.NoisyAR(n=2)
>>> est.update(toolbox.NoisyAR.simulate({"n": 2}, 4000, np.random.default_rng(0)))
>>> est.estimate()["ready"]
True
"""

from __future__ import annotations

from .._registry import register
from ._blind_fir import (
    EXAMPLE_H1,
    EXAMPLE_H2,
    BlindFIR,
    BlindFIRConfig,
    channel_error,
    normalize_channels,
    simulate_channels,
)
from ._blind_fir import solve as solve_blind_fir
from ._eiv_filter import EXAMPLE1, EIVFilter, EIVFilterConfig, simulate_noise_free
from ._interpolation import g_matrix, interpolate, steady_interpolation_variances
from ._lagcov import accumulate_outer, accumulate_sum, lagged_regressors
from ._noisy_ar import NoisyAR, NoisyARConfig, ar_variance, default_alpha, simulate_ar
from ._noisy_ar import solve as solve_noisy_ar
from ._pair import TABLE1_A, TABLE1_SIGMA1, TABLE1_SIGMA2, FrischPair, PairConfig, surface_point
from ._pair import solve as solve_pair

for _cls in (FrischPair, NoisyAR, BlindFIR, EIVFilter):
    register(_cls)


def bench_cases(quick: bool = False) -> list:
    """This family's ``frisch bench`` cases (:class:`frisch.estimators.bench.Case`)."""
    from ._bench import cases  # imported on demand: the benchmarks are not the product

    return cases(quick)

__all__ = [
    "bench_cases",
    "EXAMPLE1",
    "EXAMPLE_H1",
    "EXAMPLE_H2",
    "TABLE1_A",
    "TABLE1_SIGMA1",
    "TABLE1_SIGMA2",
    "BlindFIR",
    "BlindFIRConfig",
    "EIVFilter",
    "EIVFilterConfig",
    "FrischPair",
    "NoisyAR",
    "NoisyARConfig",
    "PairConfig",
    "accumulate_outer",
    "accumulate_sum",
    "ar_variance",
    "channel_error",
    "default_alpha",
    "g_matrix",
    "interpolate",
    "lagged_regressors",
    "normalize_channels",
    "simulate_ar",
    "simulate_channels",
    "simulate_noise_free",
    "solve_blind_fir",
    "solve_noisy_ar",
    "solve_pair",
    "steady_interpolation_variances",
    "surface_point",
]
