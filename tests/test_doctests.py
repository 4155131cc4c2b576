"""The ``>>>`` examples in every module's docstrings run (they are documentation)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

PARTS = ("frisch.estimators", "frisch.wire", "frisch.service", "frisch.clients")
MODULES = sorted({name for part in PARTS for name in (
    part, *(m.name for m in pkgutil.walk_packages(importlib.import_module(part).__path__,
                                                  part + ".")))})


def test_every_part_is_walked() -> None:
    for part in ("frisch.estimators.static", "frisch.wire", "frisch.service.daemon",
                 "frisch.clients.cli"):
        assert part in MODULES


@pytest.mark.parametrize("name", ["frisch", *MODULES])
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed"
