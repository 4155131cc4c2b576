"""The simulated example of the coloured-output-noise paper (eq. 61-62).

Linden & Burnham (2008), §5: ``(1 - 0.8 q^-1) y0 = 2 q^-1 u0``, white input
noise of variance ``sigma_u = 1`` and AR(1) output noise
``y~ = v / (1 - 0.7 q^-1)``. :func:`coloured_rows` draws rows ``[u, y]`` of it
(and of a fixed stable plant for other orders, :func:`example_system`);
:func:`true_rho` gives the true ``[r(0) .. r(na)]``. Used by the kinds'
``simulate`` and by the tests.
"""

from __future__ import annotations

import math

import numpy as np

# scipy is imported inside the functions that use it: importing it costs
# ~75 MB of RSS, which a daemon whose sessions never call them need not pay.

# paper eq. (61)-(62) example
EXAMPLE_A = (-0.8,)
EXAMPLE_B = (2.0,)
EXAMPLE_SIGMA_U = 1.0
EXAMPLE_NOISE_POLE = 0.7     # y~ = v / (1 - 0.7 q^-1), var v = 1
EXAMPLE_INPUT_POLE = 0.5     # u0 = AR(1) with this pole, unit variance (identifiable)
_BURN_IN = 500


def example_system(na: int, nb: int) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)`` of the simulated plant: the paper's eq. (61) for ``na = nb = 1``.

    Other orders get a stable plant with real poles ``0.8, -0.5, 0.6, -0.3, ...``
    and ``b = [2, -1, 0.5, ...]`` (no common factors with ``A``).
    """
    if na == 1 and nb == 1:
        return np.array(EXAMPLE_A), np.array(EXAMPLE_B)
    base = [0.8, -0.5, 0.6, -0.3, 0.4, -0.2, 0.3, -0.1]
    poles = [base[i % len(base)] * (0.97 ** (i // len(base))) for i in range(na)]
    a = np.poly(poles)[1:]
    b = 2.0 * (-0.5) ** np.arange(nb)
    return a, b


def coloured_rows(n_rows: int, rng: np.random.Generator, white_input: bool = False,
                  na: int = 1, nb: int = 1) -> np.ndarray:
    """Rows ``[u, y]`` of the paper's example (eq. 61-62), ``n_rows x 2``.

    ``a1 = -0.8``, ``b1 = 2``, ``sigma_u = 1``, ``y~ = v / (1 - 0.7 q^-1)`` with unit
    ``var v`` (``r(0) = 1.96``, ``r(1) = 1.372``). The noise-free input ``u0`` has
    unit variance: white (as the paper states -- then ``sigma_u`` is *not*
    identifiable for ``na = nb = 1``) or, by default, AR(1) with pole 0.5
    (identifiable). Other ``na, nb`` use :func:`example_system`.
    """
    from scipy import signal
    n_rows = int(n_rows)
    total = n_rows + _BURN_IN
    if white_input:
        u0 = rng.standard_normal(total)
    else:
        p = EXAMPLE_INPUT_POLE
        u0 = signal.lfilter([1.0], [1.0, -p], math.sqrt(1.0 - p * p) * rng.standard_normal(total))
    a, b = example_system(na, nb)
    y0 = signal.lfilter(np.concatenate([[0.0], b]), np.concatenate([[1.0], a]), u0)
    ynoise = signal.lfilter([1.0], [1.0, -EXAMPLE_NOISE_POLE], rng.standard_normal(total))
    unoise = math.sqrt(EXAMPLE_SIGMA_U) * rng.standard_normal(total)
    rows = np.column_stack([u0 + unoise, y0 + ynoise])[_BURN_IN:]
    return np.ascontiguousarray(rows)


def true_rho(na: int) -> np.ndarray:
    """``[r(0) .. r(na)]`` of the AR(1) output noise of eq. (62)."""
    p = EXAMPLE_NOISE_POLE
    return p ** np.arange(na + 1) / (1.0 - p * p)
