"""Covariance sub-blocks of the dynamic Frisch criteria, read off one window covariance.

``window_lags`` is the largest lag the window vector of
``_moments`` must hold for a criterion; ``extract_blocks``
reads off one ``Sigma_w`` the blocks (:class:`Blocks`) the criterion needs:
``Sigma_phibar`` (RFS paper eq. 12/14), and for Yule-Walker
``Sigma_zeta_phibar`` (RFS paper eq. 20), for covariance matching the lagged
``E[phibar_t phibar_{t-j}^T]``, j = 0..K (Guidorzi, Diversi and Soverini, Part
II eq. 27), for the shifted relation the one-lag-larger ``Sigma_{n+1}`` (Part
II eq. 13-17). All three are public names of :mod:`frisch.estimators.dynamic`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._moments import Layout


def window_lags(na: int, nb: int, n_zeta: int, criterion: str, cm_lags: int) -> int:
    """Largest lag ``L`` the window vector must hold for ``criterion``."""
    need = na + 1  # Sigma_phibar itself needs max(na, nb) = na (A3: nb <= na)
    if criterion == "yule-walker":
        need = max(need, nb + n_zeta)
    elif criterion == "covariance-matching":
        need = max(need, na + cm_lags)
    else:
        need = max(need, na + 1)
    return need


@dataclasses.dataclass
class Blocks:
    """The covariance sub-blocks one criterion needs (all from one ``Sigma_w``)."""

    sbar: np.ndarray                    # Sigma_phibar, eq. 12/14
    szp: np.ndarray | None = None       # Sigma_zeta_phibar, eq. 20 (Yule-Walker)
    lagged: np.ndarray | None = None    # E[phibar_t phibar_{t-j}^T], j=0..K (cov. matching)
    sbar1: np.ndarray | None = None     # one-lag-larger Sigma (shifted relation)


def extract_blocks(sw: np.ndarray, layout: Layout, criterion: str, n_zeta: int,
                   cm_lags: int) -> Blocks:
    idx, sign = layout.phibar()
    ss = np.outer(sign, sign)
    sbar = ss * sw[np.ix_(idx, idx)]
    out = Blocks(sbar=0.5 * (sbar + sbar.T))
    if criterion == "yule-walker":
        z = layout.zeta(n_zeta)
        out.szp = sw[np.ix_(z, idx)] * sign[None, :]
    elif criterion == "covariance-matching":
        lagged = np.empty((cm_lags + 1, idx.size, idx.size))
        for j in range(cm_lags + 1):
            jdx, _ = layout.phibar(shift=j)
            lagged[j] = ss * sw[np.ix_(idx, jdx)]
        out.lagged = lagged
    else:
        idx1, sign1 = layout.phibar(extra=1)
        s1 = np.outer(sign1, sign1) * sw[np.ix_(idx1, idx1)]
        out.sbar1 = 0.5 * (s1 + s1.T)
    return out
