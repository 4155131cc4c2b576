"""Throttled estimate publications for monitors (one thread per daemon).

A session is published when it changed since its last publication, at most every
``publish_interval`` seconds. A kind whose ``estimate()`` is slow is published
less often, so that its solve takes at most ~10% of the time between its
publications. A publication pass as a whole takes at most ``PUBLISH_SHARE`` of
wall time. Each publication also goes into the session's history ring, and its
encoded bytes become the cached reply to ``@estimate`` queries.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import zenoh

from frisch import wire

from . import logs

if TYPE_CHECKING:
    from .daemon import Daemon

PUBLISH_SHARE = 0.2   # at most this fraction of wall time goes to estimate publications
YIELD_EVERY = 0.0003  # seconds of publishing between GIL yields (query latency)


def publish_loop(d: Daemon) -> None:
    interval = max(d.cfg.publish_interval, 1.0 / d.cfg.limits.max_publish_rate)
    z = d.zsession
    wait = interval
    cpu = 0.0
    while not d._stop.wait(wait):
        # budget: publication passes take at most PUBLISH_SHARE of the daemon's time.
        # The pass's CPU time counts, not its wall time: under ingest a pass's wall
        # time includes waiting for the GIL, and budgeting it stretched the
        # publication period to ~0.5 s at 50k samples/s over 100 sessions.
        wait = max(interval, cpu * (1 - PUBLISH_SHARE) / PUBLISH_SHARE)
        with d._reg_lock:
            sessions = list(d.sessions.values())
        t0 = time.time()
        c0 = time.thread_time()
        lag = 0.0
        last_yield = time.perf_counter()
        for sess in sessions:
            if sess.version == sess.published_version or d._stop.is_set():
                continue
            now = time.perf_counter()
            if now - last_yield > YIELD_EVERY:
                time.sleep(0)          # let a waiting query thread take the GIL
                last_yield = now
            # a kind whose estimate is expensive is published less often: its
            # solve takes at most ~10% of the time between its publications
            if t0 - sess.last_publish < 10 * sess.estimate_cost:
                continue
            sess.last_publish = t0
            try:
                tag = sess.tag()
                body = d.estimate_body(sess)
                sess.published_version = body["estimate"]["stream"]["version"]
                if d.cfg.history:
                    with sess.lock:
                        sess.history.append({"time": body["time"],
                                             "estimate": without_stream(body["estimate"])})
                payload = zenoh.ZBytes(wire.encode(body))
                sess.reply_cache = (tag, payload, time.monotonic())
                z.put(d.keyexpr(sess, "estimate"), payload)
                d.counters["publications"] += 1
                if sess.last_update > 0:
                    lag = max(lag, body["time"] - sess.last_update)
            except Exception as exc:
                d._count_error("internal")
                logs.log("publish_failed", "error", limit_key=(sess.name,),
                         session=sess.name, code="internal", message=repr(exc))
        d.publish_lag = lag
        d.publish_cycle = time.time() - t0
        cpu = time.thread_time() - c0


def without_stream(est: dict[str, Any]) -> dict[str, Any]:
    out = dict(est)
    stream = out.pop("stream", None)
    if stream:
        out["stream_samples"] = stream.get("samples")
    return out


