"""Estimates solved before they are asked for, many sessions per batched call.

A publication pass hands its changed sessions here first. Sessions whose kind
has a batched solve (``Estimator.estimate_many`` overridden, e.g. ``bbrf``)
are solved a chunk at a time in one call, the same numbers as
``estimate()`` (the conformance suite checks it), and the result goes into
each session's estimate cache, so the pass's ``current_estimate`` calls (and
any query until the next sample) are lookups.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from frisch import estimators

from .session import SLOW_ESTIMATE, Session, holding

CHUNK = 16     # sessions solved per call: bounds how long their locks are held together

def overrides(cls: type, method: str) -> bool:
    """Whether kind class ``cls`` overrides ``Estimator.<method>`` (``estimate_many``,
    ``update_many``): a batched form of its own rather than one call per estimator."""
    base = getattr(estimators.Estimator, method).__func__
    return getattr(getattr(cls, method), "__func__", base) is not base


def batched(cls: type) -> bool:
    """Whether kind class ``cls`` overrides ``estimate_many`` with a batched solve."""
    return overrides(cls, "estimate_many")


def pass_chunks(sessions: Sequence[Session]) -> list[list[Session]]:
    """``sessions`` in publication order, grouped so that each group can be primed.

    Consecutive sessions of one kind class with a batched solve (and a cheap
    last estimate) form chunks of at most ``CHUNK``; every other session is a
    chunk of its own (solved by ``estimate()`` as before).
    """
    chunks: list[list[Session]] = []
    run: list[Session] = []
    for sess in sessions:
        cls = type(sess.estimator)
        if sess.estimate_cost < SLOW_ESTIMATE and batched(cls):
            if run and (type(run[0].estimator) is not cls or len(run) >= CHUNK):
                chunks.append(run)
                run = []
            run.append(sess)
            continue
        if run:
            chunks.append(run)
            run = []
        chunks.append([sess])
    if run:
        chunks.append(run)
    return chunks


def prime(chunk: Sequence[Session]) -> None:
    """Solve the stale estimates of ``chunk`` (one kind class) in one batched call.

    Every session's lock is held through the call, so each estimate is of one
    consistent state; the locks are taken in the one order :func:`.holding`
    gives, as the ingest worker's stacked update takes them, so holding several
    cannot deadlock.
    """
    with holding(chunk):
        todo = [s for s in chunk if s.estimate_is_stale()]
        if not todo:
            return
        t0 = time.thread_time()
        ests = type(todo[0].estimator).estimate_many([s.estimator for s in todo])
        cost = (time.thread_time() - t0) / len(todo)
        for sess, est in zip(todo, ests, strict=True):
            sess.store_estimate(est, cost)
