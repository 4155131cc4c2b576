"""The estimate watchers of ``frisch loadgen``: subscribers that time the estimate updates.

``Watchers`` opens ``--watchers`` zenoh sessions in the load generator's
own process, each subscribed to the run's ``@estimate`` publications; the
first records every publication's time and publisher positions, from which
:func:`frisch.clients.loadgen.match_update_latency` derives the update latency.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import zenoh

from frisch import wire
from frisch.clients import zenoh_config

MAX_ARRIVALS = 2_000_000       # estimate publications kept for the update latency


class Watchers:
    """``n`` zenoh sessions, each subscribed to the run's estimate publications.

    The first one records ``(time, session, {pub: position})`` for the update
    latency; all of them count what they receive.
    """

    def __init__(self, n: int, endpoint: str, key: str, pub_ids: set[str],
                 config_file: str | None = None) -> None:
        self.sessions: list[Any] = []
        self.subs: list[Any] = []
        self.counts = [0] * n
        self.arrivals: list[tuple[float, str, dict[str, int]]] = []
        self.pub_ids = pub_ids
        self.decode_errors = 0
        mono = time.monotonic
        for i in range(n):
            z = zenoh.open(zenoh_config(endpoint, config_file=config_file))
            self.sessions.append(z)
            if i == 0:
                self.subs.append(z.declare_subscriber(key, self._record(mono)))
            else:
                self.subs.append(z.declare_subscriber(key, self._count(i)))

    def _count(self, i: int):
        counts = self.counts

        def on_sample(_s: Any) -> None:
            counts[i] += 1

        return on_sample

    def _record(self, mono):
        arrivals = self.arrivals
        counts = self.counts
        ours = self.pub_ids

        def on_sample(s: Any) -> None:
            t = mono()
            counts[0] += 1
            if len(arrivals) >= MAX_ARRIVALS:
                return
            try:
                body = wire.decode(s.payload.to_bytes())
                pubs = body["estimate"]["stream"]["publishers"]
                arrivals.append((t, body["name"], {p: v for p, v in pubs.items() if p in ours}))
            except Exception:
                self.decode_errors += 1

        return on_sample

    def positions(self) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
        per: dict[tuple[str, str], tuple[list[float], list[int]]] = {}
        for t, name, pubs in list(self.arrivals):
            for p, v in pubs.items():
                ts, vs = per.setdefault((name, p), ([], []))
                ts.append(t)
                vs.append(v)
        return {k: (np.asarray(ts), np.asarray(vs)) for k, (ts, vs) in per.items()}

    def latest(self) -> dict[tuple[str, str], int]:
        out: dict[tuple[str, str], int] = {}
        for _t, name, pubs in list(self.arrivals):
            for p, v in pubs.items():
                key = (name, p)
                if v > out.get(key, -1):
                    out[key] = v
        return out

    def close(self) -> None:
        for sub in self.subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        for z in self.sessions:
            z.close()
        self.subs, self.sessions = [], []
