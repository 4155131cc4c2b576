"""Shared fixtures. End-to-end fixtures live in tests/e2e_support.py."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

# Property tests are reproducible by default (same examples on every run, like the
# fixed seeds of the Monte Carlo tests). HYPOTHESIS_PROFILE=explore draws fresh
# random examples, and many more of them, for a local bug hunt.
settings.register_profile("ci", derandomize=True, database=None)
settings.register_profile("explore", max_examples=2000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture
def daemon(tmp_path):
    """A real frischd on a free loopback port, and a client connected to it."""
    from tests.e2e_support import running_daemon

    with running_daemon("--publish-interval", "0.05", tmp_path=tmp_path) as (proc, client):
        yield proc, client
