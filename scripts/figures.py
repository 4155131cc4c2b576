"""Reproduce the papers' figures from a running daemon, with ``frisch plot``.

* BBRF paper (Massaroli et al.) Fig. 2, 3, 4: the solution box inside the total
  simplex with the window simplices, the solution bounds over the iterations,
  and the volumes of the box, of each window simplex and of the total simplex
  (Sec. IV: 1.5 x1 + 1.2 x2 + x3 = 0, m = 20, noise delta = 0.3 added to every
  window covariance).
* RFS paper (Linden et al.) Fig. 2: theta and the noise variances of system
  (51) over 500 samples, RFS and RAFS against RLS and the offline Frisch scheme.
* Guidorzi-Diversi-Soverini slides, Part II, Example 1: the admissible curves
  S(Sigma_1) .. S(Sigma_5) in the noise plane for the third-order system, with
  the true point P* = (0.05, 0.05).

Usage::

    .venv/bin/python scripts/figures.py                 # spawns a frischd, writes docs/img/
    .venv/bin/python scripts/figures.py --connect tcp/127.0.0.1:7447 --out /tmp/figs

Without ``--connect`` a daemon is started on a free loopback port (publication
period 0.02 s, a history ring of 2000 estimates per session) and stopped at the
end. Sessions are created under ``figures/``; samples are fed so that every
plotted point is one estimate publication, and the PNGs are drawn by the
``frisch plot`` command from the sessions' history rings. Needs matplotlib.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from frisch import estimators  # noqa: E402
from frisch.clients import Client, cli  # noqa: E402
from frisch.clients.view import WatchState, render_frame  # noqa: E402

PAPER_ALPHA = "[1.5,1.2]"                                    # BBRF Sec. IV
RFS_TRUTH = "[-1.5,0.7,1,0.5,4,1]"                           # RFS eq. 51
EX1_TRUTH = '{"sigma_y": 0.05, "sigma_u": 0.05}'             # Part II Example 1
EX1_A = [-0.4, 0.3, 0.1]        # y(t) - 0.4 y(t-1) + 0.3 y(t-2) + 0.1 y(t-3) =
EX1_B = [0.2, -0.38, 0.58]      #        0.2 u(t-1) - 0.38 u(t-2) + 0.58 u(t-3)


# ------------------------------------------------------------------ daemon
def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def spawned_daemon(history: int) -> Iterator[str]:
    """A frischd on a free loopback port; yields its endpoint, stops it at exit."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    cmd = [sys.executable, "-m", "frisch.service.main", "--id", f"figures-{os.getpid()}",
           "--listen", ep, "--publish-interval", "0.02", "--history", str(history),
           "--log-level", "warn"]
    proc = subprocess.Popen(cmd, cwd=ROOT)
    try:
        yield ep
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def connect(ep: str) -> Client:
    deadline = time.monotonic() + 20
    while True:
        try:
            c = Client(ep, timeout=5.0)
            if c.status():
                return c
            c.close()
        except Exception:
            if time.monotonic() > deadline:
                raise
        time.sleep(0.2)


class Publications:
    """Follows estimate publications so each feed step can wait for its own."""

    def __init__(self, c: Client, keyexpr: str) -> None:
        self.samples: dict[str, int] = {}
        self.cond = threading.Condition()
        self.sub = c.watch(keyexpr, self._on)

    def _on(self, body: dict[str, Any]) -> None:
        with self.cond:
            self.samples[body["name"]] = int(body["estimate"].get("samples", 0))
            self.cond.notify_all()

    def wait(self, name: str, samples: int, timeout: float = 30.0) -> None:
        with self.cond:
            if not self.cond.wait_for(lambda: self.samples.get(name, -1) >= samples, timeout):
                raise TimeoutError(f"{name}: no publication of {samples} samples")

    def close(self) -> None:
        self.sub.undeclare()


def feed_steps(c: Client, pubs: Publications, names: list[str], rows: np.ndarray,
               cuts: list[int]) -> None:
    """Feed ``rows[prev:cut]`` for every cut, then wait until each session published it."""
    prev = 0
    for cut in cuts:
        for name in names:
            c.feed(name, rows[prev:cut])
        for name in names:
            pubs.wait(name, cut)
        prev = cut


def plot(*argv: str, ep: str) -> None:
    """``frisch plot ARGV``, then the PNG reduced to a 256-colour palette (README size)."""
    print("  frisch plot " + " ".join(repr(a) if " " in a else a for a in argv), flush=True)
    rc = cli.main(["plot", *argv, "--connect", ep])
    if rc != 0:
        raise SystemExit(f"frisch plot failed with {rc}")
    shrink(Path(argv[argv.index("--out") + 1]))


def shrink(path: Path) -> None:
    from PIL import Image  # a matplotlib dependency

    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colors=256, method=Image.Quantize.FASTOCTREE)
    small.save(path, optimize=True)


# ------------------------------------------------------------------ figures
def bbrf_figures(c: Client, pubs: Publications, ep: str, out: Path, windows: int,
                 seed: int, size: str) -> None:
    """BBRF paper Fig. 2-4 from sessions figures/bbrf (m = 20) and figures/total."""
    cls = estimators.get("bbrf")
    cfg = cls.example_config()                     # n = 3, m = 20, noise_cov = delta var(x)
    m = cfg["m"]
    rows = cls.simulate(cfg, windows * m, np.random.default_rng(seed))
    c.create("figures/bbrf", "bbrf", **cfg)
    # the total simplex: one window holding every row, the same noise added (Sec. IV)
    c.create("figures/total", "bbrf", **{**cfg, "m": windows * m})
    # one publication per window for the first 30, then log-spaced iterations
    its = sorted(set(range(1, 31)) | set(np.unique(np.geomspace(30, windows, 120).astype(int))))
    print(f"BBRF: {windows} windows of {m} rows, {len(its)} publications", flush=True)
    feed_steps(c, pubs, ["figures/bbrf"], rows, [k * m for k in its])
    c.feed("figures/total", rows)
    pubs.wait("figures/total", rows.shape[0])
    hist = str(len(its) + 10)
    plot("figures/*", "--total", "figures/total",
         "--view", "simplex", "--history", hist, "--truth", PAPER_ALPHA, "--size", size,
         "--title", "BBRF Fig. 2: solution box, total simplex, window simplices",
         "--out", str(out / "bbrf-fig2-simplex.png"), ep=ep)
    plot("figures/bbrf", "--view", "bounds", "--logx", "--history", hist,
         "--truth", PAPER_ALPHA, "--size", size,
         "--title", "BBRF Fig. 3: lower and upper solution bounds (m = 20, δ = 0.3)",
         "--out", str(out / "bbrf-fig3-bounds.png"), ep=ep)
    plot("figures/bbrf", "--view", "volumes", "--logx", "--history", hist, "--size", size,
         "--title", "BBRF Fig. 4: measures of the solution box, window simplex, total simplex",
         "--out", str(out / "bbrf-fig4-volumes.png"), ep=ep)


def rfs_figure(c: Client, pubs: Publications, ep: str, out: Path, samples: int, step: int,
               seed: int, size: str) -> None:
    """RFS paper Fig. 2: system (51) under rls, rafs, rfs; frisch-dynamic offline."""
    order = {"na": 2, "nb": 2}
    rows = estimators.get("rls").simulate(order, samples, np.random.default_rng(seed))
    recursive = [k for k in ("rls", "rafs", "rfs") if k in estimators.kinds()]
    names = [f"figures/rfs-fig2/{k}" for k in recursive]
    for kind, name in zip(recursive, names, strict=True):
        c.create(name, kind, **order)
    c.create("figures/rfs-fig2/offline", "frisch-dynamic", **order)
    print(f"RFS: {samples} samples of system (51), {', '.join(recursive)} every {step} "
          "samples; offline Frisch on all of them", flush=True)
    feed_steps(c, pubs, names, rows, list(range(step, samples + 1, step)))
    c.feed("figures/rfs-fig2/offline", rows)
    pubs.wait("figures/rfs-fig2/offline", samples)
    plot("figures/rfs-fig2/*", "--view", "series", "--history", str(samples // step + 10),
         "--truth", RFS_TRUTH, "--size", size,
         "--title", "RFS Fig. 2: estimates of θ and the noise variances for system (51)",
         "--out", str(out / "rfs-fig2-estimates.png"), ep=ep)


def example1_rows(n: int, rng: np.random.Generator, noise: float = 0.05) -> np.ndarray:
    """Part II Example 1: the third-order system, white unit input, noise 0.05 on u and y."""
    from scipy.signal import lfilter

    u0 = rng.standard_normal(n + 200)
    y0 = lfilter([0.0, *EX1_B], [1.0, *EX1_A], u0)[200:]
    u0 = u0[200:]
    u = u0 + np.sqrt(noise) * rng.standard_normal(n)
    y = y0 + np.sqrt(noise) * rng.standard_normal(n)
    return np.column_stack([u, y])


def curves_figure(c: Client, pubs: Publications, ep: str, out: Path, samples: int, seed: int,
                  size: str) -> None:
    """Part II Example 1: S(Sigma_k), k = 1..5, from frisch-dynamic sessions of order k."""
    rows = example1_rows(samples, np.random.default_rng(seed))
    print(f"Example 1: S(Σ_1..5) from {samples} samples", flush=True)
    for k in range(1, 6):
        name = f"figures/example1/k{k}"
        c.create(name, "frisch-dynamic", na=k, nb=k, curve_points=200)
        c.feed(name, rows)
        pubs.wait(name, samples)
    plot("figures/example1/*", "--view", "curve", "--history", "0", "--truth", EX1_TRUTH,
         "--size", size, "--title", "Part II Example 1: admissible curves S(Σ_k), k = 1..5",
         "--out", str(out / "part2-example1-curves.png"), ep=ep)


def watch_frame(c: Client) -> str:
    state = WatchState()
    for body in c.get("figures/**", history=60).values():
        state.add_history(body)
        state.add(body)
    return render_frame(state, "figures/**")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(ROOT / "docs" / "img"), help="directory for the PNGs")
    p.add_argument("--connect", metavar="ENDPOINT",
                   help="use this daemon (default: spawn one on a free loopback port)")
    p.add_argument("--windows", type=int, default=2000, help="BBRF iterations (2000)")
    p.add_argument("--rfs-samples", type=int, default=500, help="RFS samples (500, the paper)")
    p.add_argument("--rfs-step", type=int, default=5, help="samples per RFS publication (5)")
    p.add_argument("--curve-samples", type=int, default=5000, help="Example 1 samples (5000)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--size", default="1000x700", metavar="WxH")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    history = 2000
    with contextlib.ExitStack() as stack:
        ep = args.connect or stack.enter_context(spawned_daemon(history))
        c = stack.enter_context(connect(ep))
        for name in c.list("figures/**"):          # a rerun against the same daemon
            c.delete(name)
        pubs = Publications(c, "figures/**")
        stack.callback(pubs.close)
        t0 = time.monotonic()
        bbrf_figures(c, pubs, ep, out, args.windows, args.seed, args.size)
        rfs_figure(c, pubs, ep, out, args.rfs_samples, args.rfs_step, args.seed, args.size)
        curves_figure(c, pubs, ep, out, args.curve_samples, args.seed, args.size)
        print(f"\nfrisch watch 'figures/**' --once:\n{watch_frame(c)}")
        print(f"\nwrote 5 PNGs to {out} in {time.monotonic() - t0:.0f}s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
