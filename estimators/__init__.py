"""Errors-in-variables estimators (Frisch scheme family) and their baselines.

Pure mathematics: numpy and scipy only, no I/O, no threads, no zenoh.

>>> import estimators
>>> est = estimators.create("bbrf", n=3, m=20)
>>> sorted(estimators.kinds())  # doctest: +SKIP
"""

from __future__ import annotations

import importlib

from .base import Config, Estimator, check_rows, to_plain
from .errors import ConfigError, EstimatorError, RowsError, StateVersionError, UnknownKindError
from .registry import create, from_state, get, kinds, register

# Modules that register kinds. A module listed here that does not exist yet is
# skipped, so families can land independently.
_FAMILIES = (
    "static",       # frisch, bbrf (Frisch simplex, Maxcor, bounding box)
    "dynamic",      # rls, frisch-dynamic, rafs, rfs
    "coloured",     # frisch-coloured, rfs-coloured
    "pair",         # frisch-pair (Criterion 1)
    "noisy_ar",     # noisy-ar
    "blind_fir",    # blind-fir
    "eiv_filter",   # eiv-filter
)
for _name in _FAMILIES:
    try:
        importlib.import_module(f"{__name__}.{_name}")
    except ModuleNotFoundError as _exc:  # family not written yet
        if _exc.name != f"{__name__}.{_name}":
            raise

__all__ = [
    "Config",
    "ConfigError",
    "Estimator",
    "EstimatorError",
    "RowsError",
    "StateVersionError",
    "UnknownKindError",
    "check_rows",
    "create",
    "from_state",
    "get",
    "kinds",
    "register",
    "to_plain",
]
