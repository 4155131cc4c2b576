"""The query process of ``frisch loadgen``: estimate queries at a target rate, timed.

Runs in its own process so that its timings do not include the load
generator's own GIL contention. One ``Querier`` (``declare_querier``,
``ConsolidationMode.NONE``) on either one session's ``@estimate`` key or a
wildcard over every session of the run. Query ``n`` is due at ``t0 + n /
rate``; its latency runs from that intended send time to the end of its reply
stream (every reply received), so a stall shows in every query it delays
(:func:`._latency.run_schedule`); the time from the actual ``get`` call is
reported beside it as the service time. Both go into HDR histograms: no sample
is dropped. A query that got fewer OK replies than expected counts as
``incomplete``; queries the schedule called for but that were not sent by
the deadline count as ``missed``.

Pipe protocol as in the publisher processes (:mod:`._publisher`).
"""

from __future__ import annotations

import time
from typing import Any

import msgpack
import zenoh

from ._latency import LatencyHistogram, queries_due, run_schedule
from ._workers import open_session, worker_reporting

WARMUP_QUERIES = 5


def _one(querier: Any, parameters: str = "", bundle: bool = False) -> tuple[int, int]:
    """One query -> (sessions answered, error replies); a bundle counts its ``count``."""
    ok = err = 0
    for reply in querier.get(parameters=parameters) if parameters else querier.get():
        if reply.ok is None:
            err += 1
        elif bundle:
            ok += bundle_count(reply.ok.payload.to_bytes())
        else:
            ok += 1
    return ok, err


def bundle_count(payload: bytes) -> int:
    """The ``count`` of a ``?bundle`` reply, read from its head (the bodies are not decoded).

    >>> from frisch import wire
    >>> bundle_count(wire.encode_map([("count", wire.encode(3)), ("estimates", b"\\x80")]))
    3
    """
    unpacker = msgpack.Unpacker(raw=False)
    unpacker.feed(payload[:64])
    for _ in range(unpacker.read_map_header()):
        key = unpacker.unpack()
        if key == "count":
            return int(unpacker.unpack())
        unpacker.skip()
    return 0


def query_main(conn: Any, spec: dict[str, Any], progress: Any = None, slot: int = 0) -> None:
    with worker_reporting(conn) as closing:
        session = open_session(spec)
        closing.append(session)
        querier = session.declare_querier(spec["key"], consolidation=zenoh.ConsolidationMode.NONE,
                                          timeout=float(spec["timeout"]))
        wait_until = time.monotonic() + 10.0
        while not querier.matching_status.matching and time.monotonic() < wait_until:
            time.sleep(0.01)
        params = str(spec.get("parameters", ""))     # e.g. "max_age=0.5"
        bundle = bool(spec.get("bundle"))
        warm = [_one(querier, params, bundle) for _ in range(WARMUP_QUERIES)]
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
        latency, service = LatencyHistogram(), LatencyHistogram()
        counts = {"incomplete": 0, "errors": 0}

        def on_result(n: int, result: tuple[int, int]) -> None:
            ok, err = result
            if err:
                counts["errors"] += 1
            if ok < expected:
                counts["incomplete"] += 1
            if progress is not None:
                progress[slot] = n

        now = time.monotonic()
        while now < t0:
            time.sleep(min(t0 - now, 0.01))
            now = time.monotonic()
        n = run_schedule(lambda: _one(querier, params, bundle), rate=rate, t0=t0, deadline=deadline,
                         max_queries=max_queries, clock=time.monotonic, sleep=time.sleep,
                         latency=latency, service=service, on_result=on_result)
        conn.send(("done", {"queries": n, "incomplete": counts["incomplete"],
                            "errors": counts["errors"],
                            "missed": max(0, queries_due(rate, t0, deadline, max_queries) - n),
                            "latency": latency.encode(), "service": service.encode()}))
        if conn.poll(float(spec.get("close_timeout", 300.0))):
            conn.recv()
