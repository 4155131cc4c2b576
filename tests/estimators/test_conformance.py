"""The conformance suite (:mod:`frisch.estimators.checks`) over every registered kind.

A kind passes by being registered: invalid configs are rejected naming the
parameter, bad rows leave the state unchanged, the state round-trips exactly
(through the wire codec, as snapshots do), the estimate is msgpack-able and
finite, and k single-row updates equal one k-row update where the method is
row-recursive.
"""

from __future__ import annotations

import functools

import pytest

from frisch import estimators, wire
from frisch.estimators import checks

KINDS = sorted(estimators.kinds())


def _wire_round_trip(state):
    return wire.decode(wire.encode(state))


def _checks():
    out = []
    for check in checks.all_checks():
        if check is checks.check_state_round_trip:
            out.append(pytest.param(functools.partial(check, codec=_wire_round_trip),
                                    id=check.__name__))
        else:
            out.append(pytest.param(check, id=check.__name__))
    return out


def test_registry_lists_schemas():
    info = estimators.kinds()
    assert "frisch" in info and "bbrf" in info
    for kind, entry in info.items():
        assert entry["columns"], kind
        assert isinstance(entry["config"], dict) and entry["config"], kind


def test_unknown_kind():
    with pytest.raises(estimators.UnknownKindError):
        estimators.create("no-such-kind")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("check", _checks())
def test_conformance(kind, check):
    check(kind)


class _Broken(estimators.get("rls")):
    """An RLS whose state loses the sample count on the way back: the suite must say so."""

    def _set_state(self, data):
        super()._set_state(data)
        self.samples = 0


def test_checks_catch_a_broken_kind():
    with pytest.raises(AssertionError, match="rls"):
        checks.check_state_round_trip(_Broken)
    checks.check_invalid_configs(_Broken)   # what is not broken passes
