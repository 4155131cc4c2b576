"""The ``>>>`` examples in the estimators' docstrings run (they are documentation)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import frisch.estimators

MODULES = sorted(m.name for m in pkgutil.walk_packages(frisch.estimators.__path__,
                                                        "frisch.estimators."))


@pytest.mark.parametrize("name", ["frisch.estimators", *MODULES])
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed"
