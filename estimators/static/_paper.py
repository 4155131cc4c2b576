"""The BBRF paper's simulated experiment [BBRF Sec. IV]: true coefficients,
noise variances and rows (also used by ``simulate()``, the demo and benchmarks).

[BBRF] Massaroli et al., "A Novel Recursive Linear Estimator Based on the
       Frisch Scheme" (``papers/bbrf-bounding-box-recursive-frisch.txt``).
"""

from __future__ import annotations

import numpy as np


def paper_alpha(n: int = 3) -> np.ndarray:
    """True free coefficients of the BBRF paper's model, generalised to n variables.

    [BBRF Sec. IV]: ``1.5 x_1 + 1.2 x_2 + x_3 = 0``. For n variables this uses
    ``alpha_i = 1.5 * 0.8^(i-1)`` (i = 1..n-1), which is (1.5, 1.2) for n = 3,
    with the last coefficient normalised to 1.
    """
    return 1.5 * 0.8 ** np.arange(n - 1)


def paper_noise_variances(n: int = 3, delta: float = 0.3) -> list[float]:
    """The paper's noise variances ``delta * var(x_i)`` [BBRF Sec. IV].

    ``x_1..x_{n-1}`` have unit variance and ``x_n = -sum alpha_i x_i`` has
    variance ``sum alpha_i^2`` (3.69 for n = 3). Usable as ``noise_cov``.
    """
    a = paper_alpha(n)
    return [float(delta)] * (n - 1) + [float(delta * (a @ a))]


def bbrf_paper_rows(n_rows: int, rng: np.random.Generator, delta: float = 0.3,
                    noise: bool = True, n: int = 3) -> np.ndarray:
    """Rows of the BBRF paper's experiment [BBRF Sec. IV].

    ``x_1..x_{n-1} ~ N(0, 1)`` independent, ``x_n = -(alpha . x_{1:n-1})`` with
    :func:`paper_alpha` (alpha = (1.5, 1.2) for n = 3). With ``noise`` true,
    independent Gaussian measurement noise of variance ``delta * var(x_i)`` is
    added to every variable (real noise). With ``noise`` false the rows are
    exact; the paper then adds ``diag(paper_noise_variances)`` to every window
    covariance analytically (config ``noise_cov`` of ``bbrf``).
    """
    n_rows = int(n_rows)
    if n < 2:
        raise ValueError("n must be >= 2")
    a = paper_alpha(n)
    free = rng.standard_normal((n_rows, n - 1))
    rows = np.empty((n_rows, n))
    rows[:, : n - 1] = free
    rows[:, n - 1] = -(free @ a)
    if noise:
        sd = np.sqrt(np.asarray(paper_noise_variances(n, delta)))
        rows += rng.standard_normal((n_rows, n)) * sd
    return rows
