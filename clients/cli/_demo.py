"""``frisch demo`` (and ``frischd --demo``): demo sessions fed over zenoh, live estimates.

A client like any other: it creates a few sessions on the daemon it connects
to, feeds them simulated rows and prints their estimates once a second, so a
newcomer sees the real network path, not a shortcut. ``frischd --demo`` runs
this command as a child process connected to the daemon's own endpoint.
"""

from __future__ import annotations

import argparse
import threading
import time
from typing import Any

import numpy as np
import zenoh

from frisch import estimators, wire
from frisch.clients import zenoh_config
from frisch.clients.view import summary

# (session name, kind, config); kinds that are not registered are left out.
DEMO_SESSIONS = (
    ("demo/static/bbrf", "bbrf", {"n": 3, "m": 20, "noise_cov": [0.3, 0.3, 1.107]}),
    ("demo/static/frisch", "frisch", {"n": 3}),
    ("demo/dynamic/rfs", "rfs", {"na": 2, "nb": 2}),
    ("demo/dynamic/rls", "rls", {"na": 2, "nb": 2}),
    ("demo/coloured/rfs-coloured", "rfs-coloured", {"na": 1, "nb": 1, "l": 2}),
)
ROWS_PER_MESSAGE = 50
MESSAGES_PER_SECOND = 20


class Demo:
    """Feeds :data:`DEMO_SESSIONS` through ``endpoint`` until :meth:`stop` (or forever)."""

    def __init__(self, endpoint: str, prefix: str = wire.DEFAULT_PREFIX,
                 zenoh_config_file: str | None = None) -> None:
        self.endpoint, self.prefix = endpoint, prefix
        self.zenoh_config_file = zenoh_config_file
        self._stop = threading.Event()

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> None:
        conf = zenoh_config(self.endpoint, config_file=self.zenoh_config_file)
        endpoints = [self.endpoint]
        rng = np.random.default_rng(1934)   # Frisch's year
        feeds = []
        with zenoh.open(conf) as z:
            for name, kind, config in DEMO_SESSIONS:
                if kind not in estimators.kinds():
                    continue
                reply = self._create(z, name, kind, config)
                if reply is None:
                    continue
                pub = z.declare_publisher(wire.channel_key(self.prefix, name, "samples"),
                                          congestion_control=zenoh.CongestionControl.BLOCK)
                feeds.append((name, kind, config, pub, [0]))
            print(f"frisch demo: feeding {len(feeds)} sessions on {', '.join(endpoints)} "
                  f"(prefix {self.prefix!r}); try in another shell:  "
                  f".venv/bin/frisch watch 'demo/**'", flush=True)
            t0 = time.time()
            next_print = t0 + 1.0
            while not self._stop.wait(1.0 / MESSAGES_PER_SECOND):
                for _name, kind, config, pub, seq in feeds:
                    rows = estimators.get(kind).simulate(config, ROWS_PER_MESSAGE, rng)
                    pub.put(wire.encode_samples(rows, pub="demo", seq=seq[0]))
                    seq[0] += rows.shape[0]
                if time.time() >= next_print:
                    next_print += 1.0
                    self._print(z, time.time() - t0)

    def _create(self, z: zenoh.Session, name: str, kind: str, config: dict) -> Any:
        key = wire.channel_key(self.prefix, name, "create")
        payload = wire.encode({"v": wire.VERSION, "kind": kind, "config": config,
                               "exist_ok": True})
        for reply in z.get(key, payload=payload, timeout=5.0):
            if reply.ok is not None:
                return wire.decode(reply.ok.payload.to_bytes())
            code, message = wire.decode_error(reply.err.payload.to_bytes())
            print(f"frisch demo: cannot create {name}: {code}: {message}", flush=True)
        return None

    def _print(self, z: zenoh.Session, elapsed: float) -> None:
        key = wire.channel_key(self.prefix, "demo/**", "estimate")
        lines = []
        for reply in z.get(key, timeout=2.0):
            if reply.ok is None:
                continue
            body = wire.decode(reply.ok.payload.to_bytes())
            lines.append(f"  {body['name']:<30} {body['kind']:<14} {summary(body['estimate'])}")
        print(f"[{elapsed:6.1f}s]\n" + "\n".join(sorted(lines)), flush=True)


def cmd_demo(args: argparse.Namespace) -> int:
    """Run the demo until interrupted (exit 0 on Ctrl-C or SIGTERM)."""
    try:
        Demo(args.connect, args.prefix, args.zenoh_config or None).run()
    except KeyboardInterrupt:
        pass
    return 0


def add_demo_command(subparsers: Any, common: argparse.ArgumentParser) -> None:
    """``frisch demo``: demo sessions, fed and printed live (what ``make run`` shows)."""
    s = subparsers.add_parser("demo", parents=[common],
                              help="create demo sessions, feed them, print live estimates")
    s.set_defaults(func=cmd_demo)
