"""Errors raised by estimators, each with a machine-readable ``code``.

The service maps ``code`` straight onto its error replies, so these codes are
part of the wire contract (see README, "Error codes").
"""

from __future__ import annotations


class EstimatorError(ValueError):
    """Base class: something about the request is wrong; state is unchanged."""

    code = "estimator_error"

    def __init__(self, message: str, *, code: str | None = None) -> None:
        super().__init__(message)
        if code is not None:
            self.code = code


class ConfigError(EstimatorError):
    """An invalid configuration. ``param`` names the offending parameter."""

    code = "invalid_config"

    def __init__(self, param: str, message: str) -> None:
        super().__init__(f"{param}: {message}")
        self.param = param


class CostError(ConfigError):
    """A valid config whose solve is known to cost too much (:attr:`Estimator.cost_caps`)."""

    code = "limit_exceeded"


class UnknownKindError(EstimatorError):
    code = "unknown_kind"


class RowsError(EstimatorError):
    """Bad sample rows (wrong shape or width, empty, NaN/Inf).

    Codes: ``bad_shape``, ``bad_width``, ``empty_batch``, ``non_finite``, and
    ``degenerate`` for data an estimator cannot accept (e.g. a row that would
    make a covariance singular where the method needs it invertible).
    """

    code = "bad_rows"


class StateVersionError(EstimatorError):
    """A saved state written by a different state layout of its kind (``state_version``)."""

    code = "state_version"
