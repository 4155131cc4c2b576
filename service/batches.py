"""One session's messages of an ingest pass, applied as one update.

The ingest worker (:mod:`frisch.service.ingest`) has checked every message on
its own (schema, width, sequence numbers); :func:`apply_group` joins the rows
of a session's valid messages into one array and makes one
``estimator.update`` call, so numpy's per-call overhead is paid once per
group. Every kind gives the same estimate for any split of a stream into
batches (the conformance suite checks it). When a group is rejected (a NaN
in one message, say) the messages are applied one by one, so only the bad
one is refused, with its code counted on the session.
"""

from __future__ import annotations

import time
import traceback
from typing import TYPE_CHECKING, Any

import numpy as np

from frisch import estimators, wire

from . import logs

if TYPE_CHECKING:
    from .session import Session

MAX_GROUP_ROWS = 200_000    # rows joined into one update


def apply_group(sess: Session, msgs: list[wire.Samples]) -> tuple[int, list[tuple[str, int, int]]]:
    """Apply one session's messages in order. -> (accepted rows, [(code, messages, rows)])."""
    width = sess.estimator.width
    failures: dict[str, list[int]] = {}
    with sess.lock:
        st = sess.stream
        st["messages"] += len(msgs)
        parts: list[wire.Samples] = []
        for m in msgs:
            skip = sess.position(m.pub, m.seq, m.r)
            if skip is None:
                continue                          # a replay: counted as duplicates
            if m.c != width or m.r == 0:
                code = "empty_batch" if m.r == 0 else "bad_width"
                st["rejected"] += m.r - skip
                sess.record_error(code)
                f = failures.setdefault(code, [0, 0])
                f[0] += 1
                f[1] += m.r - skip
                continue
            if skip:
                m = m.tail(skip)
            parts.append(m)
        if not parts:
            return 0, [(c, v[0], v[1]) for c, v in failures.items()]
        accepted = 0
        if len(parts) == 1 or sum(p.r for p in parts) > MAX_GROUP_ROWS:
            chunks = [[p] for p in parts] if len(parts) > 1 else [parts]
        else:
            chunks = [parts]
        for chunk in chunks:
            try:
                rows = _join(chunk, width)
                sess.estimator.update(rows)
                accepted += rows.shape[0]
            except Exception as exc:
                if len(chunk) == 1:
                    _reject(sess, chunk[0], _code(sess, exc), failures)
                    continue
                for p in chunk:                  # find the bad message(s)
                    try:
                        sess.estimator.update(_join([p], width))
                        accepted += p.r
                    except Exception as exc1:
                        _reject(sess, p, _code(sess, exc1), failures)
        if accepted:
            st["samples"] += accepted
            sess.version += 1
            sess.last_update = time.time()
    return accepted, [(c, v[0], v[1]) for c, v in failures.items()]


def _code(sess: Session, exc: Exception) -> str:
    """An estimator's refusal keeps its code; anything else is a bug, logged with a trace."""
    if isinstance(exc, estimators.EstimatorError):
        return exc.code
    logs.log("internal_error", "error", session=sess.name, code="internal", message=repr(exc),
             trace=traceback.format_exc(limit=4))
    return "internal"


def _reject(sess: Session, m: wire.Samples, code: str, failures: dict[str, list[int]]) -> None:
    sess.stream["rejected"] += m.r
    sess.record_error(code)
    f = failures.setdefault(code, [0, 0])
    f[0] += 1
    f[1] += m.r


def _join(parts: list[wire.Samples], width: int) -> np.ndarray:
    if all(p.raw is not None for p in parts):
        # a bytearray copy: estimators get a writable array that owns its memory
        raw = bytearray().join(p.raw for p in parts)  # type: ignore[misc]
        return np.frombuffer(raw, dtype="<f8").reshape(-1, width)
    arrs: list[Any] = [p.rows if p.rows is not None else
                       np.frombuffer(p.raw, dtype="<f8").reshape(-1, width) for p in parts]
    return arrs[0] if len(arrs) == 1 else np.concatenate(arrs)
