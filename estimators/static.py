"""Static Frisch-scheme estimators: kinds ``frisch`` and ``bbrf``.

The relation is ``a_1 x_1 + ... + a_n x_n = 0`` [BBRF eq. 1] (BBRF paper:
``papers/bbrf-bounding-box-recursive-frisch.txt``); one coefficient
(``normalize``, default the last, as in the paper) is fixed to 1 and the
estimates concern the n-1 others. The solution-set mathematics (OLS vertices,
Kalman's Maxcor test, simplex and box volumes) is in :mod:`estimators.frisch_set`.

Modules: :mod:`estimators.static_frisch` (kind ``frisch``),
:mod:`estimators.static_bbrf` (kind ``bbrf``), :mod:`estimators.bbrf_model`
(the paper's experiment), :mod:`estimators.static_common` (shared config
checks and estimate entries), :mod:`estimators.moments` (weighted moments,
RFS eq. 24-26) and :mod:`estimators.p2_quantile` (the robust intersection's
quantiles). Importing this module registers both kinds. Each module lists
the papers it implements.
"""

from __future__ import annotations

from .bbrf_model import bbrf_paper_rows, paper_alpha, paper_noise_variances
from .static_bbrf import BBRF, BBRFConfig
from .static_frisch import Frisch, FrischConfig

__all__ = [
    "BBRF",
    "BBRFConfig",
    "Frisch",
    "FrischConfig",
    "bbrf_paper_rows",
    "paper_alpha",
    "paper_noise_variances",
]
