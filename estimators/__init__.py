"""Errors-in-variables estimators (Frisch scheme family) and their baselines.

Pure mathematics: numpy and scipy only, no I/O, no threads, no zenoh.

The protocol (:class:`Estimator`, :class:`Config`), the registry (:func:`create`,
:func:`get`, :func:`kinds`, :func:`from_state`, :func:`register`), the errors and
the input checks are named here; the kinds live in one subpackage per family,
each registering its kinds when imported (this module imports all four):

* :mod:`frisch.estimators.static` -- ``frisch``, ``bbrf``;
* :mod:`frisch.estimators.dynamic` -- ``rls``, ``frisch-dynamic``, ``rafs``, ``rfs``;
* :mod:`frisch.estimators.coloured` -- ``frisch-coloured``, ``rfs-coloured``;
* :mod:`frisch.estimators.toolbox` -- ``frisch-pair``, ``noisy-ar``, ``blind-fir``,
  ``eiv-filter``.

:mod:`frisch.estimators.checks` is the conformance suite every kind passes, and
:mod:`frisch.estimators.bench` the micro-benchmarks behind ``frisch bench``.

>>> from frisch import estimators
>>> est = estimators.create("bbrf", n=3, m=20)
>>> est.width
3
>>> sorted(estimators.kinds())[:4]
['bbrf', 'blind-fir', 'eiv-filter', 'frisch']
"""

from __future__ import annotations

from . import coloured, dynamic, static, toolbox
from ._base import Config, Estimator
from ._errors import (
    ConfigError,
    CostError,
    EstimatorError,
    RowsError,
    StateVersionError,
    UnknownKindError,
)
from ._plain import to_plain
from ._registry import create, from_state, get, kinds, register
from ._validate import (
    check_batch,
    check_bool,
    check_choice,
    check_float,
    check_int,
    check_magnitude,
    check_rows,
)

__all__ = [
    "Config",
    "ConfigError",
    "CostError",
    "Estimator",
    "EstimatorError",
    "RowsError",
    "StateVersionError",
    "UnknownKindError",
    "check_batch",
    "check_bool",
    "check_choice",
    "check_float",
    "check_int",
    "check_magnitude",
    "check_rows",
    "coloured",
    "create",
    "dynamic",
    "from_state",
    "get",
    "kinds",
    "register",
    "static",
    "to_plain",
    "toolbox",
]
