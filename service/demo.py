"""``frischd --demo``: demo sessions fed over zenoh, live estimates on stdout.

The feed goes through a second zenoh session connected to the daemon's own
listen endpoint, so a newcomer sees the real network path, not a shortcut.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import zenoh

from frisch import estimators, wire
from frisch.wire.summary import summary

from .daemon import Daemon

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
    def __init__(self, daemon: Daemon) -> None:
        self.daemon = daemon
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="frischd-demo", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3)

    def _run(self) -> None:
        d = self.daemon
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        endpoints = d.cfg.listen or d.cfg.connect
        conf.insert_json5("connect/endpoints", str(list(endpoints)).replace("'", '"'))
        conf.insert_json5("scouting/multicast/enabled", "false")
        rng = np.random.default_rng(1934)   # Frisch's year
        feeds = []
        with zenoh.open(conf) as z:
            for name, kind, config in DEMO_SESSIONS:
                if kind not in estimators.kinds():
                    continue
                reply = self._create(z, name, kind, config)
                if reply is None:
                    continue
                pub = z.declare_publisher(wire.channel_key(d.cfg.prefix, name, "samples"),
                                          congestion_control=zenoh.CongestionControl.BLOCK)
                feeds.append((name, kind, config, pub, [0]))
            print(f"frischd demo: feeding {len(feeds)} sessions on {', '.join(endpoints)} "
                  f"(prefix {d.cfg.prefix!r}); try in another shell:  "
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

    def _create(self, z: zenoh.Session, name: str, kind: str, config: dict):
        key = wire.channel_key(self.daemon.cfg.prefix, name, "create")
        payload = wire.encode({"v": wire.VERSION, "kind": kind, "config": config,
                               "exist_ok": True})
        for reply in z.get(key, payload=payload, timeout=5.0):
            if reply.ok is not None:
                return wire.decode(reply.ok.payload.to_bytes())
            code, message = wire.decode_error(reply.err.payload.to_bytes())
            print(f"frischd demo: cannot create {name}: {code}: {message}", flush=True)
        return None

    def _print(self, z: zenoh.Session, elapsed: float) -> None:
        key = wire.channel_key(self.daemon.cfg.prefix, "demo/**", "estimate")
        lines = []
        for reply in z.get(key, timeout=2.0):
            if reply.ok is None:
                continue
            body = wire.decode(reply.ok.payload.to_bytes())
            lines.append(f"  {body['name']:<30} {body['kind']:<14} {summary(body['estimate'])}")
        print(f"[{elapsed:6.1f}s]\n" + "\n".join(sorted(lines)), flush=True)
