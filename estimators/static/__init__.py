"""Static Frisch-scheme estimators: kinds ``frisch`` and ``bbrf``.

The relation is ``a_1 x_1 + ... + a_n x_n = 0`` [BBRF eq. 1] (BBRF paper:
``papers/bbrf-bounding-box-recursive-frisch.txt``); one coefficient
(``normalize``, default the last, as in the paper) is fixed to 1 and the
estimates concern the n-1 others.

Public names:

* kinds :class:`Frisch` (``frisch``) and :class:`BBRF` (``bbrf``) with their configs;
* the solution-set mathematics (OLS vertices, Kalman's Maxcor test, simplex and
  box volumes): :func:`frisch_set`, :func:`solution_sets`, :func:`kalman_test`,
  :func:`box_volume`, :func:`window_boxes`, :class:`FrischSet`;
* the paper's reference formulation (det ratios, SVD; BBRF eq. 6-8), against
  which the fast path is tested and benchmarked: :func:`reference_vertices`,
  :func:`simplex_volume_eq8`;
* the BBRF paper's experiment: :func:`bbrf_paper_rows`, :func:`paper_alpha`,
  :func:`paper_noise_variances`.

The code is private: ``_frisch`` and ``_bbrf`` (the kinds), ``_frisch_set``,
``_reference``, ``_paper``, ``_common`` (config checks and estimate entries),
``_moments`` (weighted moments, RFS eq. 24-26) and ``_p2_quantile`` (the robust
intersection's quantiles). Each module lists the papers it implements.

>>> import numpy as np
>>> from frisch.estimators import static
>>> rows = static.bbrf_paper_rows(2000, np.random.default_rng(0))
>>> est = static.BBRF(n=3, m=50)
>>> est.update(rows)
>>> est.estimate()["samples"]
2000
"""

from __future__ import annotations

from .._registry import register
from ._bbrf import BBRF, BBRFConfig
from ._frisch import Frisch, FrischConfig
from ._frisch_set import box_volume, kalman_test, solution_sets, window_boxes
from ._paper import bbrf_paper_rows, paper_alpha, paper_noise_variances
from ._reference import reference_vertices, simplex_volume_eq8
from ._single_set import FrischSet, frisch_set

register(Frisch)
register(BBRF)


def bench_cases(quick: bool = False) -> list:
    """This family's ``frisch bench`` cases (:class:`frisch.estimators.bench.Case`)."""
    from ._bench import cases  # imported on demand: the benchmarks are not the product

    return cases(quick)

__all__ = [
    "bench_cases",
    "BBRF",
    "BBRFConfig",
    "Frisch",
    "FrischConfig",
    "FrischSet",
    "bbrf_paper_rows",
    "box_volume",
    "frisch_set",
    "kalman_test",
    "paper_alpha",
    "paper_noise_variances",
    "reference_vertices",
    "simplex_volume_eq8",
    "solution_sets",
    "window_boxes",
]
