"""Kind name -> estimator class."""

from __future__ import annotations

from typing import Any

from ._base import Estimator
from ._errors import UnknownKindError

_KINDS: dict[str, type[Estimator]] = {}


def register(cls: type[Estimator]) -> type[Estimator]:
    """Class decorator: make ``cls`` available as ``create(cls.kind, ...)``."""
    if not cls.kind:
        raise TypeError(f"{cls.__name__} has no kind")
    if cls.kind in _KINDS and _KINDS[cls.kind] is not cls:
        raise TypeError(f"kind {cls.kind!r} registered twice")
    _KINDS[cls.kind] = cls
    return cls


def get(kind: str) -> type[Estimator]:
    try:
        return _KINDS[kind]
    except (KeyError, TypeError):
        raise UnknownKindError(
            f"unknown kind {kind!r} (known: {', '.join(sorted(_KINDS))})"
        ) from None


def create(kind: str, **config: Any) -> Estimator:
    """Build an estimator of ``kind`` from keyword config (validated).

    A config beyond the kind's :attr:`~Estimator.cost_caps` (a solve known to take
    far longer than a second) raises :class:`CostError` (code ``limit_exceeded``).
    """
    cls = get(kind)
    cls.check_cost(cls.ConfigClass.from_dict(dict(config)))
    return cls(**config)


def from_state(state: dict[str, Any]) -> Estimator:
    return get(state["kind"]).from_state(state)


def kinds() -> dict[str, dict[str, Any]]:
    """Every registered kind with its row layout and config schema."""
    out = {}
    for name in sorted(_KINDS):
        cls = _KINDS[name]
        doc = (cls.__doc__ or "").strip().splitlines()
        out[name] = {
            "summary": doc[0] if doc else "",
            "columns": cls.columns,
            "row_recursive": cls.row_recursive,
            "config": cls.ConfigClass.schema(),
        }
    return out
