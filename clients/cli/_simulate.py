"""Named synthetic data scenarios for ``frisch feed --simulate``.

Each scenario is the model of a paper's example, through the kind's own
``simulate`` so data and estimator agree on the model.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# name -> (kind whose model it is, config passed to simulate, what it is)
SCENARIOS: dict[str, tuple[str, dict[str, Any], str]] = {
    "bbrf-paper": ("bbrf", {"n": 3, "m": 20, "noise_cov": [0.3, 0.3, 1.107]},
                   "BBRF paper §IV: 1.5 x1 + 1.2 x2 + x3 = 0, x1, x2 ~ N(0, 1), exact rows; "
                   "the paper adds the noise analytically: create the session with "
                   "noise_cov=[0.3,0.3,1.107]"),
    "bbrf-noisy": ("bbrf", {"n": 3, "m": 20},
                   "the BBRF paper's model with real Gaussian noise of variance 0.3 var(x_i)"),
    "rfs-paper": ("rls", {"na": 2, "nb": 2},
                  "RFS paper eq. 51: theta = [-1.5, 0.7, 1, 0.5], sigma_y = 4, sigma_u = 1"),
    "coloured-paper": ("frisch-coloured", {"na": 1, "nb": 1, "l": 2},
                       "coloured-noise paper eq. 61-62 with an AR(1) input (pole 0.5)"),
}


def scenario_names() -> list[str]:
    return [*SCENARIOS, "session"]


def rows_for(scenario: str, n_rows: int, rng: np.random.Generator, *,
             kind: str | None = None, config: dict[str, Any] | None = None) -> np.ndarray:
    """``n_rows`` rows of ``scenario``; ``session`` uses ``kind``/``config`` given."""
    from frisch import estimators

    if scenario == "session":
        if kind is None:
            raise ValueError("scenario 'session' needs the session's kind and config")
        return estimators.get(kind).simulate(config or {}, n_rows, rng)
    try:
        sk, scfg, _ = SCENARIOS[scenario]
    except KeyError:
        raise ValueError(f"unknown scenario {scenario!r} (known: "
                         f"{', '.join(scenario_names())})") from None
    return estimators.get(sk).simulate(scfg, n_rows, rng)
