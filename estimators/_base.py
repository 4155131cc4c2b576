"""The estimator protocol shared by every kind.

Modelled on river's ``learn_one`` and scikit-learn's ``partial_fit``, but
batch-first:

* a config dataclass, validated at construction (:class:`ConfigError` names the
  parameter);
* ``update(rows)`` takes a 2-D float array (one row per time step) and leaves
  the state unchanged when it raises;
* ``estimate()`` returns a plain, msgpack-able dict with finite numbers only;
* ``state()`` / ``from_state()`` round-trip the whole state exactly;
* the registry (:func:`frisch.estimators.register`) maps a kind name to the class.

Subclasses implement ``_init_state``, ``_update``, ``_estimate``,
``_get_state`` and ``_set_state``; this base does the validation and the
conversions so that every kind behaves the same at its edges.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import numpy as np

from ._errors import ConfigError, CostError, StateVersionError
from ._plain import all_finite, non_finite_paths, set_path, to_plain
from ._validate import check_batch


@dataclasses.dataclass
class Config:
    """Base for estimator configs. Subclasses add fields and ``validate()``.

    ``validate`` must raise :class:`ConfigError` naming the parameter, and may
    normalise values in place (e.g. a list into a tuple, an int into a float).
    """

    def validate(self) -> None:  # pragma: no cover - overridden
        pass

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Config:
        names = {f.name for f in dataclasses.fields(cls)}
        for key in values:
            if key not in names:
                raise ConfigError(key, f"unknown parameter (known: {', '.join(sorted(names))})")
        missing = [
            f.name
            for f in dataclasses.fields(cls)
            if f.name not in values
            and f.default is dataclasses.MISSING
            and f.default_factory is dataclasses.MISSING  # type: ignore[misc]
        ]
        if missing:
            raise ConfigError(missing[0], "required parameter is missing")
        cfg = cls(**values)
        cfg.validate()
        return cfg

    def to_dict(self) -> dict[str, Any]:
        return to_plain(dataclasses.asdict(self))

    @classmethod
    def schema(cls) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for f in dataclasses.fields(cls):
            entry: dict[str, Any] = {"type": str(f.type)}
            if f.default is not dataclasses.MISSING:
                entry["default"] = to_plain(f.default)
            elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
                entry["default"] = to_plain(f.default_factory())  # type: ignore[misc]
            else:
                entry["required"] = True
            doc = f.metadata.get("doc") if f.metadata else None
            if doc:
                entry["doc"] = doc
            out[f.name] = entry
        return out


class Estimator:
    """Base class of every estimator kind.

    Class attributes a subclass sets:

    ``kind``            registry name (``"bbrf"``).
    ``ConfigClass``     its :class:`Config` dataclass.
    ``row_recursive``   True when k single-row updates equal one k-row update
                        (to 1e-12); the conformance suite checks it.
    ``columns``         human description of a row (``"x1..xn"``, ``"u, y"``).
    ``invalid_configs`` list of ``(config, param)`` the conformance suite
                        expects to be rejected naming ``param``.
    """

    kind: ClassVar[str] = ""
    ConfigClass: ClassVar[type[Config]] = Config
    row_recursive: ClassVar[bool] = True
    columns: ClassVar[str] = ""
    invalid_configs: ClassVar[list[tuple[dict[str, Any], str]]] = []
    #: The layout of ``_get_state``'s dict. Bump it when a kind's state changes
    #: shape, so that an old snapshot is refused by name (and carried) instead of
    #: being restored wrongly.
    state_version: ClassVar[int] = 1
    #: Modules the kind imports lazily on its update/estimate path (scipy: ~75 MB
    #: of RSS). The daemon imports them when a session is created, so the first
    #: update does not stall the ingest worker for the import.
    preload: ClassVar[tuple[str, ...]] = ()
    #: True when ``_estimate`` already returns plain Python (lists, floats, ints,
    #: bools, str; no tuples, no numpy): ``estimate()`` then skips the
    #: ``to_plain`` copy (the conformance suite checks the claim).
    plain_estimate: ClassVar[bool] = False
    #: The largest ``|x|`` a row may hold (``update`` refuses larger entries with code
    #: ``degenerate``, state unchanged). Each kind derives it from the highest power of
    #: a row its accumulations form: sums of ``x x^T`` (squares) stay finite below
    #: ``1e150``; kinds that multiply covariance blocks together, or whose recursions
    #: square a residual times a gain, need a smaller bound. See ``docs/estimators``.
    max_abs: ClassVar[float] = 1e150
    #: Configuration parameters whose solve cost explodes, with the largest value
    #: :func:`frisch.estimators.create` accepts (code ``limit_exceeded``; the class
    #: itself and ``from_state`` still take any valid value). Measured costs are in
    #: ``docs/estimators``.
    cost_caps: ClassVar[dict[str, int]] = {}

    def __init__(self, **config: Any) -> None:
        self.config = self.ConfigClass.from_dict(config)
        self.samples = 0
        self._init_state()

    @classmethod
    def check_cost(cls, config: Config) -> None:
        """Raise :class:`CostError` (``limit_exceeded``, naming the parameter) when a
        validated ``config`` exceeds one of :attr:`cost_caps`."""
        for param, cap in cls.cost_caps.items():
            value = getattr(config, param, None)
            if isinstance(value, (int, float)) and value > cap:
                raise CostError(param, f"{cls.kind} with {param}={value} exceeds {cap}, the "
                                       f"largest {param} whose solve cost stays bounded (it "
                                       f"grows too fast beyond)")

    # ----------------------------------------------------------------- protocol
    @property
    def width(self) -> int:
        """Number of columns a row must have."""
        raise NotImplementedError

    def update(self, rows: Any) -> None:
        """Feed new samples, one row per time step.

        Raises :class:`RowsError` (state unchanged) on a malformed batch.
        """
        x = check_batch(rows, self.width, self.max_abs, self.kind)
        self._update(x)
        self.samples += x.shape[0]

    @classmethod
    def update_many(cls, estimators: Sequence[Estimator], batches: Sequence[Any],
                    refused: Callable[[int, Exception], None]) -> list[bool]:
        """``estimators[i].update(batches[i])`` for every i (estimators of ``cls``), same numbers.

        Each batch stands alone: one that raises leaves its estimator unchanged
        and the others go on; ``refused(i, exc)`` is called for it inside the
        handler (so a trace can be formatted there, and no exception outlives
        the call in a reference cycle). Returns, per estimator, whether its
        batch was taken. A kind may override it to update many estimators in
        stacked numpy calls (``bbrf`` does); the conformance suite checks that
        both give the same state, bit for bit.
        """
        taken = []
        for i, (est, rows) in enumerate(zip(estimators, batches, strict=True)):
            try:
                est.update(rows)
            except Exception as exc:
                refused(i, exc)
                taken.append(False)
            else:
                taken.append(True)
        return taken

    def estimate(self) -> dict[str, Any]:
        """Current estimate as a plain dict (lists, floats, ints, bools, str).

        Never raises on a degenerate state: a solve that fails (a singular or
        non-convergent eigenproblem, a root bracket that does not exist) gives
        ``ready: false`` with a ``reason`` and the flag ``solve_failed``.
        """
        return self._finish(self._estimate)

    @classmethod
    def estimate_many(cls, estimators: Sequence[Estimator]) -> list[dict[str, Any]]:
        """``[e.estimate() for e in estimators]``, the same numbers (estimators of ``cls``).

        A kind with a batched solve (one that overrides :meth:`solve_batch`:
        ``bbrf``) solves them in three steps, each of which a caller may take
        on its own: :meth:`batch_inputs` of every estimator, one
        :meth:`solve_batch` over all of them, and :meth:`estimate_solved` of
        each. The conformance suite checks that both forms agree for every kind.
        """
        if cls.solve_batch.__func__ is Estimator.solve_batch.__func__:
            return [e.estimate() for e in estimators]
        inputs = [e.batch_inputs() for e in estimators]
        return [e.estimate_solved(i, s)
                for e, i, s in zip(estimators, inputs, cls.solve_batch(inputs), strict=True)]

    def batch_inputs(self) -> Any:
        """What :meth:`solve_batch` needs of the current state: arrays it may read without
        this estimator (a kind with a batched solve overrides the three methods)."""
        raise NotImplementedError(f"{self.kind} has no batched solve")

    @classmethod
    def solve_batch(cls, inputs: Sequence[Any]) -> list[Any]:
        """The expensive part of many estimates in batched numpy calls, one result per
        ``batch_inputs()``; it touches no estimator, so it needs no lock on any."""
        raise NotImplementedError(f"{cls.kind} has no batched solve")

    def estimate_solved(self, inputs: Any, solved: Any) -> dict[str, Any]:
        """``estimate()``, given ``solve_batch``'s result for ``inputs``; call it with the
        state that :meth:`batch_inputs` read (a caller that lets samples in between
        checks that none came)."""
        raise NotImplementedError(f"{self.kind} has no batched solve")

    def _finish(self, solve: Callable[[], dict[str, Any]], finite: bool = False
                ) -> dict[str, Any]:
        """``estimate()`` around ``solve`` (the kind's ``_estimate`` or its batched form).

        ``finite``: the solve's caller has already checked that every number in
        its plain result is finite (the walk over the tree is then skipped).
        """
        try:
            est = solve()
        except (ArithmeticError, ValueError) as exc:   # LinAlgError is a ValueError
            est = {"ready": False, "flags": ["solve_failed"],
                   "reason": f"no solution for this state ({type(exc).__name__}: {exc})"}
        out: dict[str, Any] = {"kind": self.kind, "samples": int(self.samples)}
        out.update(est)
        out.setdefault("ready", True)
        flags = list(out.get("flags", []))
        plain = out if self.plain_estimate else to_plain(out)
        if not (finite and plain is out) and not all_finite(plain):   # rare: null them
            for path in non_finite_paths(plain):
                set_path(plain, path, None)
                flags.append(f"non_finite:{path}")
        if flags:
            plain["flags"] = flags
        return plain

    def reset(self) -> None:
        """Forget every sample; keep the config."""
        self.samples = 0
        self._init_state()

    def state(self) -> dict[str, Any]:
        """Whole state: kind, config, sample count and the kind's arrays.

        Values are Python scalars, strings, lists, dicts and numpy arrays; the
        service's codec serialises arrays exactly (dtype, shape, raw bytes).
        """
        return {
            "kind": self.kind,
            "state_version": self.state_version,
            "config": self.config.to_dict(),
            "samples": int(self.samples),
            "data": self._get_state(),
        }

    def state_nbytes(self) -> int:
        """Approximate memory of :meth:`state`'s data: array bytes, string lengths, 8 per scalar.

        What the service counts against its state limits; cheaper than :meth:`state`
        (no copy of the config, the arrays are not converted).
        """
        return _nbytes(self._get_state())

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> Estimator:
        """The estimator that ``state()`` described (raises :class:`StateVersionError`
        for a state of another layout; a state without ``state_version`` is version 1)."""
        version = state.get("state_version", 1)
        if version != cls.state_version:
            raise StateVersionError(f"{cls.kind} state of version {version!r}; this build "
                                    f"reads version {cls.state_version}")
        obj = cls(**state["config"])
        obj.samples = int(state["samples"])
        obj._set_state(state["data"])
        return obj

    # -------------------------------------------------------------- simulation
    @classmethod
    def example_config(cls) -> dict[str, Any]:
        """A small valid config (used by the conformance suite and demos)."""
        raise NotImplementedError

    @classmethod
    def simulate(cls, config: dict[str, Any], n_rows: int, rng: np.random.Generator) -> np.ndarray:
        """Synthetic rows from the kind's model (the papers' example where one exists)."""
        raise NotImplementedError

    # ------------------------------------------------------------ to implement
    def _init_state(self) -> None:
        raise NotImplementedError

    def _update(self, x: np.ndarray) -> None:
        raise NotImplementedError

    def _estimate(self) -> dict[str, Any]:
        raise NotImplementedError

    def _get_state(self) -> dict[str, Any]:
        raise NotImplementedError

    def _set_state(self, data: dict[str, Any]) -> None:
        raise NotImplementedError


# --------------------------------------------------------------------- helpers
def _nbytes(obj: Any) -> int:
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes)
    if isinstance(obj, dict):
        return sum(_nbytes(v) for v in obj.values()) + 8 * len(obj)
    if isinstance(obj, (list, tuple)):
        return sum(_nbytes(v) for v in obj) + 8
    if isinstance(obj, (str, bytes)):
        return len(obj)
    return 8
