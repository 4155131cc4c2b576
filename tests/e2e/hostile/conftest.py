"""The shared daemon of a test module (one per module: xdist spreads the modules)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

from tests.e2e.hostile.harness import (
    CONTROL,
    CONTROL_CFG,
    CONTROL_KIND,
    STATE_LIMIT,
    Frischd,
    Hostile,
    simulate,
    wait_for,
)


@pytest.fixture(scope="module")
def hostile(tmp_path_factory) -> Iterator[Hostile]:
    tmp = tmp_path_factory.mktemp("hostile")
    # no periodic heap trims: the cases bound RSS growth against what the allocator
    # kept from the cases before, and a trim between two cases would move that baseline
    # (test_memory_publisher_ids_of_1MiB's second round grew 74 MiB after one).
    # tests/service/test_trim.py checks the trims themselves.
    d = Frischd(tmp, "--publish-interval", "0.05", "--history", "100",
                "--limit", f"max_state_bytes={STATE_LIMIT}",
                "--malloc-trim-interval", "0").connect()
    try:
        d.create(CONTROL, CONTROL_KIND, CONTROL_CFG)
        d.feed(CONTROL, simulate(CONTROL_KIND, CONTROL_CFG, 300, 1), pub="ctl")
        h = Hostile(d)
        # the publisher caches the control's reply once published (a query before that
        # caches one with an earlier "time"): wait until it is stable over 6 intervals
        def stable() -> bool:
            first = h.control()[0]
            time.sleep(0.3)
            return h.control()[0] == first

        wait_for(stable, 10.0, "a stable control reply")
        yield h
    finally:
        d.stop()
