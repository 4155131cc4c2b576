#!/usr/bin/env python
"""Where a daemon's time goes per message while it ingests: py-spy on a spawned frischd.

    .venv/bin/python scripts/profile_daemon.py [--seconds 5] [--top 25] -- \\
        --sessions 1 --rows 1 --duration 10 --watchers 0

Starts ``frischd`` on a free loopback port, drives it with ``frisch loadgen
--connect ... <loadgen args>``, and after ``--warmup`` seconds samples the
daemon with ``py-spy record --format raw`` (every thread, ``--rate`` Hz).
The daemon's ``messages`` counter before and after the sampling window gives
the messages ingested in it, so every function's share becomes µs of CPU per
message. Prints per-thread totals, then the top functions by self and by
inclusive time. Needs ``py-spy`` (``pip install py-spy``) and ptrace rights.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

from frisch import wire  # noqa: E402
from frisch.clients.loadgen import SpawnedDaemon  # noqa: E402

LINE = re.compile(r"^(?P<stack>.*) (?P<count>\d+)$")
THREAD = re.compile(r"^thread \((?P<tid>[^)]*)\)(?::\s*(?P<name>.*))?$")


def parse_raw(path: str) -> tuple[collections.Counter, collections.Counter, collections.Counter,
                                  int]:
    """-> (samples per thread, self samples per frame, inclusive samples per frame, total)."""
    threads: collections.Counter = collections.Counter()
    self_c: collections.Counter = collections.Counter()
    incl: collections.Counter = collections.Counter()
    total = 0
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            m = LINE.match(line.rstrip("\n"))
            if not m:
                continue
            n = int(m["count"])
            frames = m["stack"].split(";")
            tname = "?"
            t = THREAD.match(frames[0])
            if t:
                tname = (t["name"] or t["tid"]).strip()
                frames = frames[1:]
                if frames and not frames[0].startswith(("Thread.", "<module>")) \
                        and "(" not in frames[0]:
                    tname, frames = frames[0], frames[1:]
            threads[tname] += n
            total += n
            if not frames:
                self_c["(no python frame)"] += n
                continue
            self_c[_short(frames[-1])] += n
            for f in {_short(f) for f in frames}:
                incl[f] += n
    return threads, self_c, incl, total


def _short(frame: str) -> str:
    """``func (path/file.py:123)`` -> ``func (file.py)``, so lines of a function add up."""
    m = re.match(r"^(?P<fn>.*) \((?P<file>[^:()]*):\d+\)$", frame)
    if not m:
        return frame
    path = m["file"]
    parts = path.split("/")
    short = "/".join(parts[-2:]) if len(parts) > 1 else path
    return f"{m['fn']} ({short})"


def counters(client, prefix: str, daemon_id: str) -> tuple[int, int]:
    """(messages, queries) counted by the daemon so far."""
    for st in client.request(wire.daemon_key(prefix, daemon_id, "status"), timeout=5.0):
        return int(st["counters"]["messages"]), int(st["counters"]["queries"])
    return 0, 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=5.0, help="py-spy sampling window (5)")
    p.add_argument("--warmup", type=float, default=2.0, help="seconds of load before sampling")
    p.add_argument("--rate", type=int, default=250, help="py-spy samples per second (250)")
    p.add_argument("--top", type=int, default=25)
    p.add_argument("--daemon-arg", action="append", default=[])
    p.add_argument("--daemon-cmd", help="command line to run instead of frischd (a variant "
                                        "under test), e.g. 'python my_frischd.py'")
    p.add_argument("--raw-out", help="keep py-spy's raw (collapsed) output here")
    p.add_argument("--native", action="store_true", help="include native frames (py-spy --native)")
    p.add_argument("loadgen", nargs=argparse.REMAINDER, help="-- then frisch loadgen arguments")
    args = p.parse_args()
    lg_args = [a for a in args.loadgen if a != "--"] or [
        "--sessions", "1", "--rows", "1", "--duration", "10", "--watchers", "0"]
    pyspy = shutil.which("py-spy") or str(Path(sys.executable).parent / "py-spy")
    if not os.path.exists(pyspy):
        print("py-spy not found: pip install py-spy", file=sys.stderr)
        return 2
    prefix = "frisch"
    daemon = SpawnedDaemon(prefix=prefix, publish_interval=None, extra_args=args.daemon_arg,
                           command=shlex.split(args.daemon_cmd) if args.daemon_cmd else None)
    client = None
    lg = None
    raw = args.raw_out or tempfile.mktemp(prefix="pyspy-", suffix=".txt")
    try:
        client = daemon.connect(5.0)
        daemon.wait_ready(client)
        frisch = str(Path(sys.executable).parent / "frisch")
        lg = subprocess.Popen([frisch, "loadgen", "--connect", daemon.endpoint, "--json",
                               *lg_args], stdout=subprocess.PIPE, text=True)
        started = time.monotonic() + 300.0         # wait for publishing to begin (bounded)
        while counters(client, prefix, daemon.id)[0] == 0 and time.monotonic() < started:
            if lg.poll() is not None:
                raise RuntimeError("frisch loadgen exited before publishing")
            time.sleep(0.1)
        time.sleep(args.warmup)
        (m0, q0), t0 = counters(client, prefix, daemon.id), time.monotonic()
        cmd = [pyspy, "record", "--pid", str(daemon.pid), "--duration", str(int(args.seconds)),
               "--rate", str(args.rate), "--format", "raw", "--output", raw, "--threads", "--gil",
               "--nonblocking"]
        if args.native:
            cmd.append("--native")
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=args.seconds + 30)
        (m1, q1), t1 = counters(client, prefix, daemon.id), time.monotonic()
        out, _ = lg.communicate(timeout=600)
        lg = None
        result = json.loads(out) if out.strip() else {}
    finally:
        if lg is not None:
            lg.terminate()
            lg.wait(10)
        if client is not None:
            client.close()
        daemon.stop()
    threads, self_c, incl, total = parse_raw(raw)
    n_msgs, n_q = max(m1 - m0, 1), q1 - q0
    window = t1 - t0
    us = 1e6 / args.rate                     # CPU microseconds one sample stands for
    print(f"loadgen: {' '.join(lg_args)}")
    print(f"window {window:.2f}s: {n_msgs} messages ({n_msgs / window:,.0f}/s), {n_q} queries; "
          f"loadgen sent {result.get('messages_per_s') or 0:,.0f} msg/s, accounted "
          f"{result.get('accounted_samples_per_s') or 0:,.0f} samples/s, lost {result.get('lost')}")
    print(f"{total} samples holding the GIL at {args.rate} Hz = {total * us / 1e6:.2f} s of "
          f"Python in {window:.2f} s = {total * us / n_msgs:.2f} us/message"
          + (f", {total * us / n_q:.0f} us/query" if n_q else ""))

    def line(n: int, label: str) -> str:
        per_q = f"{n * us / n_q:10.1f}" if n_q else ""
        return f"  {n * us / n_msgs:9.2f} {per_q} {100 * n / max(total, 1):5.1f}%  {label}"

    head = "  us/msg" + ("     us/query" if n_q else "") + "  share"
    print(f"\nper thread:\n{head}")
    for name, n in threads.most_common():
        print(line(n, name))
    for title, counter in (("self", self_c), ("inclusive", incl)):
        print(f"\ntop {args.top} by {title} time:\n{head}")
        for fn, n in counter.most_common(args.top):
            print(line(n, fn))
    if not args.raw_out:
        os.unlink(raw)
    return 0


if __name__ == "__main__":
    sys.exit(main())
