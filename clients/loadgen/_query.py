"""The query process of ``frisch loadgen``: estimate queries at a target rate, timed.

Runs in its own process so that its timings do not include the load
generator's own GIL contention. One ``Querier`` (``declare_querier``,
``ConsolidationMode.NONE``) on either one session's ``@estimate`` key or a
wildcard over every session of the run; a query's latency runs from the
``get`` call to the end of its reply stream (every reply received). A query
that got fewer OK replies than expected counts as ``incomplete``.

Pipe protocol as in the publisher processes (:mod:`._publisher`).
"""

from __future__ import annotations

import time
import traceback
from typing import Any

import zenoh

from ._stats import Decimator
from ._workers import open_session

WARMUP_QUERIES = 5


def _one(querier: Any, parameters: str = "") -> tuple[int, int]:
    ok = err = 0
    for reply in querier.get(parameters=parameters) if parameters else querier.get():
        if reply.ok is not None:
            ok += 1
        else:
            err += 1
    return ok, err


def query_main(conn: Any, spec: dict[str, Any], progress: Any = None, slot: int = 0) -> None:
    session = None
    try:
        session = open_session(spec)
        querier = session.declare_querier(spec["key"], consolidation=zenoh.ConsolidationMode.NONE,
                                          timeout=float(spec["timeout"]))
        wait_until = time.monotonic() + 10.0
        while not querier.matching_status.matching and time.monotonic() < wait_until:
            time.sleep(0.01)
        params = str(spec.get("parameters", ""))     # e.g. "max_age=0.5"
        warm = [_one(querier, params) for _ in range(WARMUP_QUERIES)]
        conn.send(("ready", {"warmup_replies": [w[0] for w in warm]}))
        if not conn.poll(float(spec.get("go_timeout", 120.0))):
            raise TimeoutError("no go from the load generator")
        msg = conn.recv()
        if msg[0] != "go":
            return
        _, t0, deadline = msg
        rate = float(spec["rate"])
        expected = int(spec["expected"])
        max_queries = int(spec.get("max_queries", 10_000_000))
        lat = Decimator(int(spec.get("record_cap", 200_000)))
        mono = time.monotonic
        perf = time.perf_counter
        n = incomplete = errors = 0
        now = mono()
        while now < t0:
            time.sleep(min(t0 - now, 0.01))
            now = mono()
        while n < max_queries:
            now = mono()
            if now >= deadline:
                break
            due = t0 + n / rate
            if now < due:
                time.sleep(min(due - now, 0.05))
                continue
            a = perf()
            ok, err = _one(querier, params)
            dt = perf() - a
            n += 1
            if lat.offer():
                lat.add(dt)
            if err:
                errors += 1
            if ok < expected:
                incomplete += 1
            if progress is not None:
                progress[slot] = n
        conn.send(("done", {"queries": n, "incomplete": incomplete, "errors": errors,
                            "latencies": lat.items}))
        if conn.poll(float(spec.get("close_timeout", 300.0))):
            conn.recv()
    except Exception:
        try:
            conn.send(("error", traceback.format_exc(limit=6)))
        except Exception:
            pass
    finally:
        if session is not None:
            session.close()
        conn.close()
