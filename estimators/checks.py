"""The conformance suite every estimator kind passes (as ``river.checks`` is for river).

Each check takes a kind name or an :class:`~frisch.estimators.Estimator` subclass
and raises :class:`AssertionError` with a message naming the kind and what
differs. :func:`check_estimator` runs them all; :func:`all_checks` lists them so
a test suite can parametrize over kinds and checks::

    import pytest
    from frisch import estimators
    from frisch.estimators import checks

    @pytest.mark.parametrize("kind", sorted(estimators.kinds()))
    @pytest.mark.parametrize("check", checks.all_checks(), ids=lambda c: c.__name__)
    def test_conformance(kind, check):
        check(kind)

What the checks need from a kind: ``example_config()`` (a small valid config),
``simulate(config, n_rows, rng)`` (rows from its model), ``invalid_configs``
(configs it must reject, each naming the parameter) and ``row_recursive``.

>>> from frisch.estimators import checks
>>> checks.check_estimator("rls")
>>> [c.__name__ for c in checks.all_checks()][:2]
['check_schema', 'check_invalid_configs']
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any

import msgpack
import numpy as np

from ._base import Estimator
from ._errors import ConfigError, RowsError
from ._registry import get

#: Rows fed before most checks.
N_ROWS = 240

Codec = Callable[[dict[str, Any]], dict[str, Any]]


# ----------------------------------------------------------------- helpers
def _cls(kind: str | type[Estimator]) -> type[Estimator]:
    return get(kind) if isinstance(kind, str) else kind


def _fed(cls: type[Estimator], n_rows: int = N_ROWS,
         seed: int = 1) -> tuple[Estimator, dict[str, Any], np.ndarray]:
    cfg = cls.example_config()
    est = cls(**cfg)
    rows = cls.simulate(cfg, n_rows, np.random.default_rng(seed))
    assert rows.shape == (n_rows, est.width), (
        f"{cls.kind}: simulate() gave shape {rows.shape}, expected {(n_rows, est.width)}")
    est.update(rows)
    return est, cfg, rows


def _walk_numbers(obj: Any, path: str = "") -> Iterator[tuple[str, float]]:
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _walk_numbers(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _walk_numbers(v, f"{path}[{i}]")
    elif isinstance(obj, float):
        yield path, obj


def assert_close(a: Any, b: Any, path: str = "", rtol: float = 1e-10,
                 atol: float = 1e-12) -> None:
    """Equal trees, floats to ``rtol``/``atol`` (batching changes rounding only)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys differ"
        for k in a:
            assert_close(a[k], b[k], f"{path}.{k}", rtol, atol)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{path}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_close(x, y, f"{path}[{i}]", rtol, atol)
    elif isinstance(a, float) or isinstance(b, float):
        assert b is not None and a is not None, f"{path}: {a!r} vs {b!r}"
        assert math.isclose(a, b, rel_tol=rtol, abs_tol=atol), f"{path}: {a!r} != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def assert_same_state(a: Any, b: Any, path: str = "") -> None:
    """Exact equality of two ``state()`` trees (arrays compared bit for bit)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys differ"
        for k in a:
            assert_same_state(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), f"{path}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_state(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, (
            f"{path}: array dtype/shape differ")
        assert a.tobytes() == b.tobytes(), f"{path}: array bytes differ"
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), f"{path}: nan != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


# ------------------------------------------------------------------ checks
def check_schema(kind: str | type[Estimator]) -> None:
    """The kind describes its rows (``columns``) and has a non-empty config schema."""
    cls = _cls(kind)
    assert cls.kind, f"{cls.__name__} has no kind"
    assert cls.columns, f"{cls.kind}: no columns description"
    schema = cls.ConfigClass.schema()
    assert isinstance(schema, dict) and schema, f"{cls.kind}: empty config schema"


def check_invalid_configs(kind: str | type[Estimator]) -> None:
    """Every config in ``invalid_configs`` and an unknown parameter are rejected by name."""
    cls = _cls(kind)
    assert cls.invalid_configs, f"{cls.kind} lists no invalid configs to check"
    base = cls.example_config()
    for overrides, param in [*cls.invalid_configs, ({"no_such_parameter": 1},
                                                     "no_such_parameter")]:
        try:
            cls(**{**base, **overrides})
        except ConfigError as exc:
            assert exc.param == param, (
                f"{cls.kind}: {overrides} rejected naming {exc.param!r}, expected {param!r}: "
                f"{exc}")
        else:
            raise AssertionError(f"{cls.kind}: config {overrides} was accepted")


def check_bad_rows_leave_state_unchanged(kind: str | type[Estimator]) -> None:
    """Malformed batches raise :class:`RowsError` and change neither state nor estimate."""
    cls = _cls(kind)
    est, _, rows = _fed(cls)
    before = est.state()
    est_before = est.estimate()
    w = est.width
    bad_batches = {
        "empty": np.zeros((0, w)),
        "wrong width": np.zeros((3, w + 1)),
        "1-D": np.zeros(w),
        "3-D": np.zeros((2, w, 1)),
        "NaN": np.vstack([rows[:3], np.full((1, w), np.nan)]),
        "Inf": np.vstack([rows[:3], np.full((1, w), np.inf)]),
        "not numbers": [["a"] * w],
    }
    for name, bad in bad_batches.items():
        try:
            est.update(bad)
        except RowsError:
            pass
        else:
            raise AssertionError(f"{cls.kind}: a batch ({name}) was accepted")
        assert_same_state(before, est.state(), f"{cls.kind} state after a bad batch ({name})")
    assert est.estimate() == est_before, f"{cls.kind}: estimate changed after bad batches"


def check_estimate_is_plain_and_finite(kind: str | type[Estimator]) -> None:
    """The estimate is msgpack-able as is, finite, and not flagged ``non_finite``."""
    cls = _cls(kind)
    est, _, _ = _fed(cls)
    out = est.estimate()
    assert out["kind"] == cls.kind, f"{cls.kind}: estimate says kind {out['kind']!r}"
    assert out["samples"] == N_ROWS, f"{cls.kind}: samples {out['samples']} != {N_ROWS}"
    assert isinstance(out["ready"], bool), f"{cls.kind}: ready is {out['ready']!r}"
    packed = msgpack.packb(out)             # plain types only: no default hook
    assert msgpack.unpackb(packed) == out, f"{cls.kind}: estimate changes through msgpack"
    for path, value in _walk_numbers(out):
        assert math.isfinite(value), f"{cls.kind}{path} = {value}"
    flagged = [f for f in out.get("flags", []) if f.startswith("non_finite")]
    assert not flagged, f"{cls.kind}: {flagged}"


def check_fresh_estimate_is_not_ready(kind: str | type[Estimator]) -> None:
    """Before any sample the estimate says ``ready: false`` with a reason, finite and plain."""
    cls = _cls(kind)
    out = cls(**cls.example_config()).estimate()
    assert out["samples"] == 0, f"{cls.kind}: fresh estimate has samples {out['samples']}"
    assert out["ready"] is False and out.get("reason"), f"{cls.kind}: fresh estimate {out}"
    msgpack.packb(out)
    for path, value in _walk_numbers(out):
        assert math.isfinite(value), f"{cls.kind}{path} = {value}"


def check_state_round_trip(kind: str | type[Estimator], codec: Codec | None = None) -> None:
    """``from_state(state())`` is the same estimator, and both continue identically.

    ``codec`` maps a state to what a snapshot would restore (e.g. the service's
    ``lambda st: wire.decode(wire.encode(st))``); by default the state itself.
    """
    cls = _cls(kind)
    est, cfg, _ = _fed(cls)
    st = est.state()
    restored = cls.from_state(codec(st) if codec else st)
    assert_same_state(st, restored.state(), f"{cls.kind} restored state")
    assert restored.estimate() == est.estimate(), f"{cls.kind}: restored estimate differs"
    more = cls.simulate(cfg, 37, np.random.default_rng(7))
    est.update(more)
    restored.update(more)
    assert_same_state(est.state(), restored.state(), f"{cls.kind} state after more rows")
    assert restored.estimate() == est.estimate(), (
        f"{cls.kind}: restored estimator diverges after more rows")


def check_reset_forgets_samples(kind: str | type[Estimator]) -> None:
    """``reset()`` gives the state of a fresh estimator of the same config."""
    cls = _cls(kind)
    est, cfg, _ = _fed(cls)
    est.reset()
    assert_same_state(cls(**cfg).state(), est.state(), f"{cls.kind} state after reset")


def check_single_rows_equal_one_batch(kind: str | type[Estimator]) -> None:
    """Where ``row_recursive``: k single-row updates equal one k-row update (to 1e-10)."""
    cls = _cls(kind)
    if not cls.row_recursive:
        return
    cfg = cls.example_config()
    rows = cls.simulate(cfg, 120, np.random.default_rng(3))
    one = cls(**cfg)
    one.update(rows)
    many = cls(**cfg)
    for r in rows:
        many.update(r[None, :])
    assert_close(one.estimate(), many.estimate(), f"{cls.kind} single rows vs one batch")


def check_split_batches_equal_one_batch(kind: str | type[Estimator]) -> None:
    """Any split of a stream gives the same estimate (all kinds, recursive or not)."""
    cls = _cls(kind)
    cfg = cls.example_config()
    rows = cls.simulate(cfg, 200, np.random.default_rng(4))
    one = cls(**cfg)
    one.update(rows)
    split = cls(**cfg)
    for chunk in np.array_split(rows, [13, 50, 51, 140]):
        split.update(chunk)
    assert_close(one.estimate(), split.estimate(), f"{cls.kind} split batches vs one batch")


#: Finite magnitudes :func:`check_extreme_rows` feeds (beyond every kind's sums of squares).
EXTREME = (1e300, 1e200, 1e155)


def check_extreme_rows(kind: str | type[Estimator]) -> None:
    """Finite extreme rows are refused (state unchanged) or digested; good rows then
    give a plain, finite estimate, and ``estimate()`` never raises.

    Each of :data:`EXTREME` goes in one row, once in every column and once in the
    last column only. A refusal is a :class:`RowsError` that leaves the state
    unchanged, bit for bit. After the row, 120 good rows follow: the estimate must
    be msgpack-able, finite and not flagged ``non_finite`` (``ready: false`` with a
    ``reason`` is allowed: one dominant row may leave a plain sum without a
    solution).
    """
    cls = _cls(kind)
    cfg = cls.example_config()
    more = cls.simulate(cfg, 120, np.random.default_rng(11))
    for big in EXTREME:
        for where in ("every column", "last column"):
            est, _, rows = _fed(cls)
            bad = rows[-1:].copy()
            if where == "every column":
                bad[:] = big
            else:
                bad[0, -1] = big
            before = est.state()
            try:
                est.update(bad)
            except RowsError:
                assert_same_state(before, est.state(),
                                  f"{cls.kind} state after a refused row of {big:g} ({where})")
            what = f"{cls.kind} after a row of {big:g} ({where}) and good rows"
            est.update(more)
            try:
                out = est.estimate()
            except Exception as exc:
                raise AssertionError(f"{what}: estimate() raised {exc!r}") from None
            msgpack.packb(out)
            for path, value in _walk_numbers(out):
                assert math.isfinite(value), f"{what}: {path} = {value}"
            flagged = [f for f in out.get("flags", []) if f.startswith("non_finite")]
            assert not flagged, f"{what}: {flagged}"
            if not out["ready"]:
                assert out.get("reason"), f"{what}: not ready without a reason"


def check_estimate_many_equals_estimate(kind: str | type[Estimator]) -> None:
    """``cls.estimate_many(ests)`` gives what each ``estimate()`` gives (to 1e-12 relative).

    Kinds with a batched solve (``bbrf``) override ``estimate_many``; the others
    inherit the one-by-one form. Estimators of several stream lengths (none,
    a partial window, many windows) are solved together; each one's own
    ``estimate()`` afterwards must not be changed by the batched solve's caches.
    A kind that claims ``plain_estimate`` must return exact plain types.
    """
    cls = _cls(kind)
    cfg = cls.example_config()
    ests = [cls(**cfg) for _ in range(7)]
    for i, n_rows in enumerate((0, 1, 7, 37, N_ROWS, 2 * N_ROWS, N_ROWS)):
        if n_rows:
            ests[i].update(cls.simulate(cfg, n_rows, np.random.default_rng(11 + i)))
    single = [type(e).from_state(e.state()).estimate() for e in ests]
    for what, many in (("estimate_many", cls.estimate_many(ests)),
                       ("estimate_many again", cls.estimate_many(ests)),
                       ("estimate() after estimate_many", [e.estimate() for e in ests])):
        assert len(many) == len(single), f"{cls.kind}: {what} gave {len(many)} estimates"
        for i, (a, b) in enumerate(zip(many, single, strict=True)):
            assert_close(a, b, f"{cls.kind} {what} [{i}]", rtol=1e-12, atol=0.0)
            if cls.plain_estimate:
                _assert_plain_types(a, f"{cls.kind} {what} [{i}]")


def check_update_many_equals_update(kind: str | type[Estimator]) -> None:
    """``cls.update_many`` leaves each estimator as its own ``update`` calls do, bit for bit.

    Kinds with a stacked update (``bbrf``) override ``update_many``. Seven
    estimators, each with its own stream in batches of its own size (a row, a
    partial window, several windows), get three rounds by ``update_many`` and
    seven more by ``update``; round two hides a NaN and a wrong-width batch,
    round three one beyond ``max_abs``: refused in place with ``update``'s code.
    """
    cls = _cls(kind)
    cfg = cls.example_config()
    sizes = (1, 3, 7, 19, 20, 41, N_ROWS)
    streams = [cls.simulate(cfg, 3 * size, np.random.default_rng(21 + i))
               for i, size in enumerate(sizes)]
    many, single = ([cls(**cfg) for _ in sizes] for _ in range(2))
    for rnd in range(3):
        batches: list[Any] = [s[rnd * n:(rnd + 1) * n] for s, n in zip(streams, sizes, strict=True)]
        if rnd == 1:
            batches[2] = np.vstack([batches[2][:-1], np.full((1, many[2].width), np.nan)])
            batches[4] = np.zeros((3, many[4].width + 1))
        elif rnd == 2:
            batches[3] = np.full((2, many[3].width), 2.0 * cls.max_abs)
        codes: dict[int, str] = {}

        def refused(i: int, exc: Exception, codes: dict[int, str] = codes) -> None:
            assert isinstance(exc, RowsError), f"{cls.kind}: update_many raised {exc!r}"
            codes[i] = exc.code

        taken = cls.update_many(many, batches, refused)
        for i, (est, rows) in enumerate(zip(single, batches, strict=True)):
            what = f"{cls.kind} update_many round {rnd} [{i}]"
            try:
                est.update(rows)
            except RowsError as exc:
                assert not taken[i] and codes.get(i) == exc.code, (
                    f"{what}: update refused {exc.code!r}, update_many gave "
                    f"{taken[i]}, {codes.get(i)!r}")
            else:
                assert taken[i] and i not in codes, f"{what}: refused {codes.get(i)!r}"
            assert_same_state(many[i].state(), est.state(), what)


def _assert_plain_types(obj: Any, path: str) -> None:
    t = type(obj)
    if t is dict:
        for k, v in obj.items():
            assert type(k) is str, f"{path}: key {k!r}"
            _assert_plain_types(v, f"{path}.{k}")
    elif t is list:
        for i, v in enumerate(obj):
            _assert_plain_types(v, f"{path}[{i}]")
    else:
        assert obj is None or t in (float, int, bool, str), f"{path}: {t.__name__} {obj!r}"


def all_checks() -> list[Callable[..., None]]:
    """Every check, in the order :func:`check_estimator` runs them."""
    return [
        check_schema,
        check_invalid_configs,
        check_bad_rows_leave_state_unchanged,
        check_estimate_is_plain_and_finite,
        check_fresh_estimate_is_not_ready,
        check_state_round_trip,
        check_reset_forgets_samples,
        check_single_rows_equal_one_batch,
        check_split_batches_equal_one_batch,
        check_extreme_rows,
        check_estimate_many_equals_estimate,
        check_update_many_equals_update,
    ]


def check_estimator(kind: str | type[Estimator], codec: Codec | None = None) -> None:
    """Run every check on ``kind`` (``codec`` as in :func:`check_state_round_trip`)."""
    for check in all_checks():
        if check is check_state_round_trip:
            check(kind, codec)
        else:
            check(kind)
