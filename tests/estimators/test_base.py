"""The estimator base class: plain conversion and the non-finite safety net."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from frisch import estimators
from frisch.estimators import Config, ConfigError, Estimator, RowsError, check_rows
from frisch.estimators._plain import all_finite


@dataclasses.dataclass
class _Cfg(Config):
    n: int = 2


class _Leaky(Estimator):
    """Not registered: an estimator whose _estimate leaks NaN/Inf."""

    kind = "leaky"
    ConfigClass = _Cfg

    @property
    def width(self) -> int:
        return 2

    def _init_state(self) -> None:
        pass

    def _update(self, x: np.ndarray) -> None:
        pass

    def _estimate(self) -> dict:
        return {"a": np.array([1.0, np.nan]), "b": {"c": [[0.5, np.inf]], "d": np.float64(2)},
                "e": float("-inf"), "ok": [1, 2.5], "flags": ["own"]}


def test_non_finite_values_become_null_with_a_flag():
    est = _Leaky().estimate()
    assert est["a"] == [1.0, None]
    assert est["b"] == {"c": [[0.5, None]], "d": 2.0}
    assert est["e"] is None and est["ok"] == [1, 2.5]
    assert est["flags"] == ["own", "non_finite:a[1]", "non_finite:b.c[0][1]", "non_finite:e"]
    assert type(est["b"]["d"]) is float


@pytest.mark.parametrize("tree,finite", [
    ({"a": [1.0, 2.0]}, True), ([[1.0], [float("nan")]], False), ([True, 3, None, "x"], True),
    ({"a": [float("inf"), float("-inf")]}, False), (2.0, True),
    ({"a": [1e308, 1e308]}, False),   # the sum overflows: only sends to the exact check
    (["flag", float("nan")], False), ([1, "a", float("inf")], False), ([None, float("nan")], False),
    ([[1.0, 2.0], {"b": [float("nan")]}], False), ([2, [3.0, float("-inf")]], False), ([], True),
])
def testall_finite(tree, finite):
    assert all_finite(tree) is finite


def test_huge_finite_values_survive_the_exact_check():
    class Huge(_Leaky):
        def _estimate(self) -> dict:
            return {"a": [1e308, 1e308]}

    est = Huge().estimate()
    assert est["a"] == [1e308, 1e308] and "flags" not in est


def test_config_rejects_unknown_and_missing():
    @dataclasses.dataclass
    class Needs(Config):
        k: int

    with pytest.raises(ConfigError) as info:
        Needs.from_dict({})
    assert info.value.param == "k"
    with pytest.raises(ConfigError) as info:
        Needs.from_dict({"k": 1, "x": 2})
    assert info.value.param == "x"


def test_check_rows_codes():
    for rows, code in (([[1.0, 2.0, 3.0]], "bad_width"), (np.zeros((0, 2)), "empty_batch"),
                       ([1.0, 2.0], "bad_shape"), ([[1.0, np.nan]], "non_finite"),
                       ([["a", "b"]], "bad_shape")):
        with pytest.raises(RowsError) as info:
            check_rows(rows, 2)
        assert info.value.code == code


def test_state_carries_its_layout_version_and_another_is_refused() -> None:
    est = estimators.create("frisch", n=3)
    est.update(np.eye(3))
    state = est.state()
    assert state["state_version"] == type(est).state_version == 1
    assert estimators.from_state(state).state()["data"]["weight"] == 3.0
    legacy = {k: v for k, v in state.items() if k != "state_version"}   # before versions
    assert estimators.from_state(legacy).samples == 3
    with pytest.raises(estimators.StateVersionError) as err:
        estimators.from_state({**state, "state_version": 2})
    assert err.value.code == "state_version" and "version 2" in str(err.value)
