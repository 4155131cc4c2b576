"""``frisch plot`` end to end: a real daemon, its history ring, the CLI writing PNGs."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from frisch import estimators
from frisch.clients import Client, cli
from tests.clients.test_plot import assert_drawn

pytestmark = pytest.mark.e2e

CHUNKS = 8


def feed_published(c: Client, name: str, rows: np.ndarray, chunks: int = CHUNKS) -> None:
    """Feed ``rows`` in ``chunks`` pieces, each one published before the next is sent."""
    for piece in np.array_split(rows, chunks):
        c.feed(name, piece)
        target = c.stats(name)[name]["stream"]["samples"]
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            hist = c.get(name, history=1000)[name].get("history") or []
            if hist and hist[-1]["estimate"].get("samples") == target:
                break
            time.sleep(0.03)
        else:
            raise AssertionError(f"{name}: no publication of {target} samples")


def run(*argv: str) -> int:
    return cli.main(list(argv))


def test_plot_cli_against_a_daemon(daemon, tmp_path: Path, capsys) -> None:
    proc, c = daemon
    ep = proc.endpoint
    cfg = estimators.get("bbrf").example_config()
    c.create("exp/bbrf", "bbrf", **cfg)
    c.create("exp/frisch", "frisch", n=3)
    rows = estimators.get("bbrf").simulate(cfg, 400, np.random.default_rng(5))
    noisy = estimators.get("frisch").simulate({"n": 3}, 400, np.random.default_rng(5))
    feed_published(c, "exp/bbrf", rows)
    c.feed("exp/frisch", noisy)

    # a fresh client process-side: the history comes from the daemon's ring
    out = tmp_path / "box.png"
    assert run("plot", "exp/bbrf", "--connect", ep, "--out", str(out), "--size", "640x480",
               "--truth", "[1.5,1.2]", "--history", "50") == 0
    said = capsys.readouterr().out
    assert "view simplex" in said and f"{CHUNKS} history points" in said
    assert_drawn(out.read_bytes(), (640, 480))

    for view in ("bounds", "volumes"):
        out = tmp_path / f"{view}.png"
        assert run("plot", "exp/*", "--connect", ep, "--out", str(out), "--view", view,
                   "--size", "500x400", "--dpi", "80", "--truth", "[1.5,1.2]") == 0
        assert_drawn(out.read_bytes(), (500, 400))

    out = tmp_path / "now.png"                   # no history: the current estimate only
    assert run("plot", "exp/frisch", "--connect", ep, "--out", str(out), "--history", "0",
               "--size", "320x240") == 0
    assert_drawn(out.read_bytes(), (320, 240))


def test_plot_cli_errors(daemon, tmp_path: Path, capsys) -> None:
    proc, c = daemon
    ep = proc.endpoint
    out = tmp_path / "none.png"
    assert run("plot", "nobody/here", "--connect", ep, "--out", str(out)) == 1
    assert "no session matches" in capsys.readouterr().err
    assert not out.exists()
    c.create("exp/f", "frisch", n=3)
    c.feed("exp/f", estimators.get("frisch").simulate({"n": 3}, 50, np.random.default_rng(1)))
    assert run("plot", "exp/f", "--connect", ep, "--out", str(out), "--view", "curve") == 1
    assert "curve" in capsys.readouterr().err
    assert run("plot", "exp/f", "--connect", ep, "--out", str(out), "--size", "big") == 2
    with pytest.raises(SystemExit):
        run("plot", "exp/f", "--connect", ep)            # --out is required
