"""``frisch watch`` end to end: record a daemon's estimate publications, render frames."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pytest

from frisch import estimators
from frisch.clients import cli
from frisch.clients.view import WatchState, render_frame

pytestmark = pytest.mark.e2e


def test_frame_from_publications_recorded_off_a_daemon(daemon, capsys) -> None:
    proc, c = daemon
    cfg = estimators.get("bbrf").example_config()
    c.create("line/bbrf", "bbrf", **cfg)
    c.create("line/frisch", "frisch", n=3)
    rows = estimators.get("bbrf").simulate(cfg, 600, np.random.default_rng(2))
    noisy = estimators.get("frisch").simulate({"n": 3}, 600, np.random.default_rng(2))

    recorded: list[dict[str, Any]] = []
    lock = threading.Lock()

    def on_pub(body: dict[str, Any]) -> None:
        with lock:
            recorded.append(body)

    sub = c.watch("line/**", on_pub)
    try:
        for k in range(6):
            c.feed("line/bbrf", rows[k * 100:(k + 1) * 100])
            c.feed("line/frisch", noisy[k * 100:(k + 1) * 100])
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                with lock:
                    got = {b["name"]: b["estimate"]["samples"] for b in recorded}
                if got.get("line/bbrf") == got.get("line/frisch") == (k + 1) * 100:
                    break
                time.sleep(0.02)
            else:
                raise AssertionError(f"publications of {(k + 1) * 100} samples missing: {got}")
    finally:
        sub.undeclare()

    state = WatchState()
    for body in recorded:
        state.add(body)
    frame = render_frame(state, "line/**")
    rows_by_name = {line.split()[0]: line for line in frame.splitlines()[3:]}
    assert set(rows_by_name) == {"line/bbrf", "line/frisch"}
    for name, kind in (("line/bbrf", "bbrf"), ("line/frisch", "frisch")):
        row = rows_by_name[name]
        assert row.split()[1] == kind and row.split()[2] == "600"
        assert "center=[" in row and "/s" in row
    assert len(state.trails["line/bbrf"]) >= 6

    # the CLI: one frame, seeded from the daemon's history ring
    assert cli.main(["watch", "line/**", "--connect", proc.endpoint, "--once"]) == 0
    out = capsys.readouterr().out
    assert "2 sessions" in out.splitlines()[0]
    assert any(line.startswith("line/bbrf ") and " 600 " in line for line in out.splitlines())
    assert cli.main(["watch", "line/bbrf", "--connect", proc.endpoint, "--once",
                     "--spark", "box_volume", "--ascii"]) == 0
    out = capsys.readouterr().out
    assert "trend box_volume" in out and "\nline/bbrf (bbrf): samples=600" in out
