"""Shared fixtures. End-to-end fixtures live in tests/e2e_support.py."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture
def daemon(tmp_path):
    """A real frischd on a free loopback port, and a client connected to it."""
    from tests.e2e_support import running_daemon

    with running_daemon("--publish-interval", "0.05", tmp_path=tmp_path) as (proc, client):
        yield proc, client
