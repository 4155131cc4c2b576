"""Shared fixtures. End-to-end fixtures live in tests/e2e_support.py."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
