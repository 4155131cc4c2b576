"""One session's messages of an ingest pass: checked, then applied as one update.

:func:`check_messages` checks the payloads that arrived on one session's
samples key. A stretch of them that is one publisher's consecutive run in
the clients' exact layout is decoded at once
(:func:`frisch.wire.parse_samples_run`, no dict per message); every other
payload is checked on its own (:func:`frisch.wire.parse_samples`, then JSON
or CSV text). Then :func:`apply_group` joins the rows
of a session's valid messages into one array and makes one
``estimator.update`` call, so numpy's per-call overhead is paid once per
group. Every kind gives the same estimate for any split of a stream into
batches (the conformance suite checks it). When a group is rejected (a NaN
in one message, say) the messages are applied one by one, so only the bad
one is refused, with its code counted on the session.
"""

from __future__ import annotations

import itertools
import time
import traceback
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from frisch import estimators, wire

from . import logs
from .prime import overrides
from .session import holding_free

if TYPE_CHECKING:
    from .config import Limits
    from .session import Session

MAX_GROUP_ROWS = 200_000    # rows joined into one update
#: sessions per update_many call, the default of ``stacked_updates``: it bounds how long
#: locks are held and how long a pass goes without a pause for queries (at 32, a fourth
#: of a ``monitoring`` pass went in stretches over 1 ms; at 16, 13-21 %; docs/figures.md)
STACK = 16
RUN_MIN = 8     # payloads of one key tried as one run: below, one by one is cheaper


def check_messages(payloads: list[bytes], width: int, lim: Limits, group: list[wire.Samples],
                   bad: Callable[[wire.WireError], None]) -> int:
    """Check ``payloads`` (one session's key, in order) into ``group``.

    ``bad`` is told the :class:`frisch.wire.WireError` of each refused payload
    while it is handled (so no exception, its traceback and the decoded
    message it holds outlive the handler). Returns how many messages were
    decoded as runs. Runs of at least ``RUN_MIN`` equal-length messages are
    tried as one (the whole list first, then each stretch of equal lengths:
    a seq that widens changes the length); whatever is not a run is checked
    message by message.
    """
    stretches = [payloads]
    if len(payloads) >= RUN_MIN:
        run = _as_run(payloads, width, lim)
        if run is not None:
            group.append(run)
            return run.messages
        stretches = [list(same) for _, same in itertools.groupby(payloads, len)]
    in_runs = 0
    parse = wire.parse_samples
    for same in stretches:
        run = _as_run(same, width, lim) if RUN_MIN <= len(same) < len(payloads) else None
        if run is not None:
            group.append(run)
            in_runs += run.messages
            continue
        for payload in same:
            try:
                if len(payload) > lim.max_payload_bytes:
                    raise wire.WireError("too_large", f"payload of {len(payload)} bytes exceeds "
                                                      f"max_payload_bytes={lim.max_payload_bytes}")
                group.append(parse(payload, lim.max_rows_per_message, lim.max_width))
            except wire.WireError as exc:
                text = _text(payload, exc, lim, bad)
                if text is not None:
                    group.append(text)
    return in_runs


def _as_run(payloads: list[bytes], width: int, lim: Limits) -> wire.Samples | None:
    """``payloads`` as one run of ``width`` columns, or None (check them one by one)."""
    if len(payloads[0]) > lim.max_payload_bytes:
        return None
    run = wire.parse_samples_run(payloads, lim.max_rows_per_message, lim.max_width)
    return run if run is not None and run.c == width else None


def _text(payload: bytes, exc: wire.WireError, lim: Limits, bad: Callable[[wire.WireError], None]
          ) -> wire.Samples | None:
    """A payload msgpack refused: JSON or CSV samples, or None after telling ``bad`` why."""
    fmt = (wire.text_format(payload, getattr(payload, "encoding", None))
           if exc.code == "bad_payload" else None)          # too_large stays too_large
    if fmt is None:
        bad(exc)
        return None
    try:
        rows, pub, seq = wire.decode_text_samples(payload, fmt, max_rows=lim.max_rows_per_message,
                                                  max_cols=lim.max_width)
    except wire.WireError as exc1:
        bad(exc1)
        return None
    return wire.Samples(rows, None, rows.shape[0], rows.shape[1], pub, seq)


def apply_group(sess: Session, msgs: list[wire.Samples]) -> tuple[int, list[tuple[str, int, int]]]:
    """Apply one session's messages in order. -> (accepted rows, [(code, messages, rows)])."""
    failures: dict[str, list[int]] = {}
    with sess.lock:
        parts = _admit(sess, msgs, failures)
        accepted = 0
        if parts:
            if len(parts) == 1 or sum(p.r for p in parts) > MAX_GROUP_ROWS:
                chunks = [[p] for p in parts] if len(parts) > 1 else [parts]
            else:
                chunks = [parts]
            for chunk in chunks:
                accepted += _apply(sess, chunk, failures)
            _finish(sess, accepted)
    return accepted, _listed(failures)


def apply_groups(groups: dict[Session, list[wire.Samples]], between: Callable[[], None],
                 stack: int = STACK, changed: Callable[[Sequence[str]], None] | None = None
                 ) -> list[tuple[Session, int, list[tuple[str, int, int]]]]:
    """Every session's messages, as :func:`apply_group` would, fewer numpy calls.

    Sessions of a kind with a stacked update (``Estimator.update_many``
    overridden: ``bbrf``) are updated ``stack`` at a time by one
    ``update_many`` call, holding the locks of those that are free together
    (:func:`.holding_free`: a session a query holds is updated on its own after,
    so the worker never waits for a lock while it holds others); the others
    one by one. A session whose stacked batch is refused falls back
    to its messages one by one, as in :func:`apply_group`. ``between`` runs
    between two units of work (the worker's yield to queries). -> one
    ``(session, accepted rows, failures)`` per session. ``changed`` is told the
    names of each unit's sessions once it is done, before the next ``between``
    (the registry's change journal, :mod:`.journal`).
    """
    out: list[tuple[Session, int, list[tuple[str, int, int]]]] = []
    pending: dict[type, list[tuple[Session, list[wire.Samples]]]] = {}

    def done(names: Sequence[str]) -> None:
        if changed is not None:
            changed(names)

    for sess, msgs in groups.items():
        cls = type(sess.estimator)
        if stack <= 1 or not stacked(cls):
            between()
            out.append((sess, *apply_group(sess, msgs)))
            done((sess.name,))
            continue
        run = pending.setdefault(cls, [])
        run.append((sess, msgs))
        if len(run) >= stack:
            between()
            out.extend(_apply_stacked(run))
            done([s.name for s, _ in run])
            run.clear()
    for run in pending.values():
        if run:
            between()
            out.extend(_apply_stacked(run))
            done([s.name for s, _ in run])
    return out


def stacked(cls: type) -> bool:
    """Whether kind class ``cls`` overrides ``update_many`` with a stacked update."""
    return overrides(cls, "update_many")


def _apply_stacked(run: list[tuple[Session, list[wire.Samples]]]
                   ) -> list[tuple[Session, int, list[tuple[str, int, int]]]]:
    out: list[tuple[Session, int, list[tuple[str, int, int]]]] = []
    with holding_free([sess for sess, _ in run]) as busy:
        ready: dict[type, list[tuple[Session, list[wire.Samples], dict, np.ndarray]]] = {}
        for sess, msgs in run:
            if busy and sess in busy:
                continue                      # a query holds it: on its own, below
            failures: dict[str, list[int]] = {}
            parts = _admit(sess, msgs, failures)
            rows = None
            if parts and (len(parts) == 1 or sum(p.r for p in parts) <= MAX_GROUP_ROWS):
                try:
                    rows = _join(parts, sess.estimator.width)
                except Exception:             # as in apply_group: each part on its own
                    rows = None
            if rows is not None:
                ready.setdefault(type(sess.estimator), []).append((sess, parts, failures, rows))
                continue
            accepted = sum(_apply(sess, [p], failures) for p in parts)
            _finish(sess, accepted)
            out.append((sess, accepted, _listed(failures)))
        for cls, items in ready.items():
            codes: dict[int, str | None] = {}

            def refused(i: int, exc: Exception, items: list = items, codes: dict = codes) -> None:
                sess, parts = items[i][0], items[i][1]
                codes[i] = _code(sess, exc) if _single(parts) else None

            taken = cls.update_many([it[0].estimator for it in items], [it[3] for it in items],
                                    refused)
            for i, (sess, parts, failures, rows) in enumerate(items):
                accepted = (rows.shape[0] if taken[i]
                            else _after_refusal(sess, parts, codes[i], failures))
                _finish(sess, accepted)
                out.append((sess, accepted, _listed(failures)))
    for sess, msgs in run:
        if busy and sess in busy:
            out.append((sess, *apply_group(sess, msgs)))
    return out


def _admit(sess: Session, msgs: list[wire.Samples], failures: dict[str, list[int]]
           ) -> list[wire.Samples]:
    """Sequence and width checks of one session's messages (its lock held): the parts to apply."""
    width = sess.estimator.width
    st = sess.stream
    st["messages"] += sum(m.messages for m in msgs)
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
    return parts


def _apply(sess: Session, chunk: list[wire.Samples], failures: dict[str, list[int]]) -> int:
    """One update of ``chunk``'s rows; on a refusal, :func:`_after_refusal`. -> rows taken."""
    try:
        rows = _join(chunk, sess.estimator.width)
        sess.estimator.update(rows)
        return rows.shape[0]
    except Exception as exc:
        return _after_refusal(sess, chunk, _code(sess, exc) if _single(chunk) else None,
                              failures)


def _single(chunk: list[wire.Samples]) -> bool:
    return len(chunk) == 1 and chunk[0].messages == 1


def _after_refusal(sess: Session, chunk: list[wire.Samples], code: str | None,
                   failures: dict[str, list[int]]) -> int:
    """A refused ``chunk``: one message is rejected with ``code``; several (a run split
    back into its messages) are applied one by one, so only the bad ones are refused."""
    if code is not None:
        _reject(sess, chunk[0], code, failures)
        return 0
    accepted = 0
    width = sess.estimator.width
    for p in [piece for m in chunk for piece in m.pieces()]:
        try:
            sess.estimator.update(_join([p], width))
            accepted += p.r
        except Exception as exc1:
            _reject(sess, p, _code(sess, exc1), failures)
    return accepted


def _finish(sess: Session, accepted: int) -> None:
    if accepted:
        sess.stream["samples"] += accepted
        sess.version += 1
        sess.last_update = time.time()


def _listed(failures: dict[str, list[int]]) -> list[tuple[str, int, int]]:
    return [(c, v[0], v[1]) for c, v in failures.items()]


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
