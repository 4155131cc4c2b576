"""Estimates solved before they are asked for, many sessions per batched call.

A publication pass (and a wildcard query) hands its changed sessions here first.
Sessions whose kind has a batched solve (``Estimator.solve_batch`` overridden,
e.g. ``bbrf``) are solved in three steps: each session's
``batch_inputs()`` is read under its own lock, one ``solve_batch`` call solves
a whole chunk with no lock held, and each estimate is finished under its own
lock again, if no sample came in between (else the session stays stale and is
solved when it is next read). The numbers are those of ``estimate()`` (the
conformance suite checks it), and the result goes into each session's
estimate cache, so the pass's ``current_estimate`` calls (and any query until
the next sample) are lookups.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from frisch import estimators

from .session import SLOW_ESTIMATE, Session

#: sessions per batched solve: the solve's numpy calls cost the same for 16 covariances
#: as for 64 (~0.6 ms a stack here), and no lock is held through it; a chunk is also
#: the unit between the publication pass's GIL yields
CHUNK = 64


def overrides(cls: type, method: str) -> bool:
    """Whether kind class ``cls`` overrides ``Estimator.<method>`` (``solve_batch``,
    ``update_many``): a batched form of its own rather than one call per estimator."""
    base = getattr(estimators.Estimator, method).__func__
    return getattr(getattr(cls, method), "__func__", base) is not base


def batched(cls: type) -> bool:
    """Whether kind class ``cls`` has a batched solve (overrides ``solve_batch``)."""
    return overrides(cls, "solve_batch")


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


def _nothing() -> None:
    pass


def prime(chunk: Sequence[Session], between: Callable[[], None] = _nothing) -> None:
    """Solve the stale estimates of ``chunk`` (one kind class) in one batched call.

    One session lock at a time, never several: each session's inputs are read
    under its lock, the batched solve runs with no lock held (a query or the
    ingest worker meanwhile waits for none of them), and each estimate is
    stored under its lock only if the session's version (and estimator) is still
    the one its inputs were read at: an estimate is always of one consistent
    state. ``between`` runs between two sessions and before the solve, with no
    lock held (the publication pass's pause: a 64-session chunk takes a few ms).
    """
    taken = []
    for sess in chunk:
        between()
        with sess.lock:
            if sess.estimate_is_stale():
                est = sess.estimator
                taken.append((sess, est, sess.version, est.batch_inputs()))
    if not taken:
        return
    between()
    t0 = time.thread_time()
    solved = type(taken[0][1]).solve_batch([inputs for *_, inputs in taken])
    share = (time.thread_time() - t0) / len(taken)
    for (sess, est, version, inputs), result in zip(taken, solved, strict=True):
        between()
        with sess.lock:
            if sess.version != version or sess.estimator is not est \
                    or not sess.estimate_is_stale():
                continue          # samples came meanwhile: solved when next read
            t1 = time.thread_time()
            value = est.estimate_solved(inputs, result)
            sess.store_estimate(value, share + time.thread_time() - t1)
