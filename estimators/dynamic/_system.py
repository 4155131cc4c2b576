"""The simulated EIV system of the dynamic kinds (RFS paper eq. 1-3, its example eq. 51).

``arx_rows`` gives rows ``[u1 .. um, y]`` of ``A(q^-1) y0 = B(q^-1) u0``
measured with white, mutually uncorrelated noises (RFS paper eq. 1-3, A5-A6;
MISO: one ``B`` and one input noise variance per input); its defaults are the
paper's example, eq. 51 (``PAPER_A``, ``PAPER_B``, ``PAPER_SIGMA_Y``,
``PAPER_SIGMA_U``). ``default_system`` is the system the dynamic kinds'
``simulate`` uses for given orders. All are public names of
:mod:`frisch.estimators.dynamic`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

# scipy is imported inside the functions that use it: importing it costs
# ~75 MB of RSS, which a daemon whose sessions never call them need not pay.

# --------------------------------------------------------------------------- simulation
PAPER_A = (-1.5, 0.7)          # RFS paper eq. 51
PAPER_B = (1.0, 0.5)
PAPER_SIGMA_Y = 4.0
PAPER_SIGMA_U = 1.0


def arx_rows(n_rows: int, rng: np.random.Generator, *,
             a: Sequence[float] = PAPER_A,
             b: Sequence[float] | Sequence[Sequence[float]] = PAPER_B,
             sigma_u: float | Sequence[float] = PAPER_SIGMA_U,
             sigma_y: float = PAPER_SIGMA_Y,
             u_std: float = 1.0, burn_in: int = 200) -> np.ndarray:
    """Rows ``[u1 .. um, y]`` of the EIV system of RFS paper eq. 1-3 (default: eq. 51).

    The noise-free inputs are white Gaussian of standard deviation ``u_std``
    (the paper: unit variance); ``b`` is one coefficient list (SISO) or one list
    per input; ``sigma_u`` one variance or one per input. The first ``burn_in``
    samples are simulated and dropped so the output is stationary.
    """
    from scipy.signal import lfilter
    b_list = [list(map(float, b))] if np.ndim(b) == 1 else [list(map(float, x)) for x in b]
    m = len(b_list)
    su = np.broadcast_to(np.asarray(sigma_u, dtype=np.float64), (m,))
    total = int(n_rows) + int(burn_in)
    den = np.r_[1.0, np.asarray(a, dtype=np.float64)]
    u0 = u_std * rng.standard_normal((total, m))
    y0 = np.zeros(total)
    for i, bi in enumerate(b_list):
        y0 += lfilter(np.r_[0.0, bi], den, u0[:, i])
    u = u0 + np.sqrt(su)[None, :] * rng.standard_normal((total, m))
    y = y0 + np.sqrt(sigma_y) * rng.standard_normal(total)
    return np.column_stack([u, y])[burn_in:]


def default_system(na: int, nb: int, m: int) -> dict[str, Any]:
    """The system ``simulate`` uses for given orders (eq. 51 when na = nb = 2, m = 1).

    Other orders: ``A`` with distinct real poles evenly spaced from 0.8 down to
    -0.7 (0.8 alone when na = 1), input ``i`` with ``b = (-0.6)^i`` times
    ``[1, 0.5, -0.3, 0.2, -0.1, 0.05, 0.3, -0.2, 0.1, 0.1][:nb]`` rotated by ``i``,
    noise variances 0.1 on every signal, unit-variance white inputs.
    """
    if (na, nb, m) == (2, 2, 1):
        return {"a": PAPER_A, "b": PAPER_B, "sigma_u": PAPER_SIGMA_U, "sigma_y": PAPER_SIGMA_Y}
    poles = np.linspace(0.8, -0.7, na) if na > 1 else np.array([0.8])
    a = tuple(np.poly(poles)[1:].tolist())
    base = [1.0, 0.5, -0.3, 0.2, -0.1, 0.05, 0.3, -0.2, 0.1, 0.1]
    b = [tuple(((-0.6) ** i * np.roll(np.resize(base, nb), i)).tolist()) for i in range(m)]
    return {"a": a, "b": b[0] if m == 1 else b, "sigma_u": 0.1, "sigma_y": 0.1}
