"""The ``@estimate`` queryable: one reply per matching session, from cached bytes.

A mixin of :class:`service.daemon.Daemon` (it uses the daemon's registry,
counters and error replies). Query parameters: ``history=N`` (the last N
published estimates) and ``max_age=S`` (a reply built up to S seconds ago
is acceptable), separated by ``;``.
"""

from __future__ import annotations

import math
import time
import traceback
from typing import TYPE_CHECKING, Any

import zenoh

from frisch import wire

from . import logs
from .errors import DaemonError

if TYPE_CHECKING:
    from .session import Session

MAX_AGE_LIMIT = 3600.0     # seconds: the largest ?max_age= an estimate query may ask for


class EstimateQueries:
    """``_on_estimate`` and the reply cache it serves from."""

    def _on_estimate(self, query: zenoh.Query) -> None:
        self.counters["queries"] += 1
        with query:
            try:
                key = str(query.key_expr)
                params = query.parameters
                history = _int_param(params, "history", 0)
                max_age = _float_param(params, "max_age", 0.0, MAX_AGE_LIMIT)
                for sess in self.matching(key, "estimate"):
                    payload = (wire.encode(self.estimate_body(sess, history=history)) if history
                               else self.estimate_payload(sess, max_age))
                    query.reply(self.keyexpr(sess, "estimate"), payload)
            except DaemonError as exc:
                self._reply_err(query, exc.code, exc.message)
            except Exception as exc:
                self._count_error("internal")
                logs.log("internal_error", "error", code="internal", message=repr(exc),
                         trace=traceback.format_exc(limit=3))
                self._reply_err(query, "internal", repr(exc))

    def estimate_payload(self, sess: Session, max_age: float = 0.0) -> zenoh.ZBytes:
        """The encoded estimate reply, re-encoded only when the session changed.

        A wildcard get over 1000 quiet sessions then costs 1000 replies, not
        1000 estimate copies and encodings (and not 1000 copies of the bytes
        into zenoh: the cache holds a ``ZBytes``). ``time`` in the body is when
        the reply was built. With ``max_age > 0`` (the ``?max_age=S`` query
        parameter) a cached reply built at most that many seconds ago is served
        even if samples arrived since: a monitor polling 1000 busy sessions
        then reads what the publisher already built instead of solving 1000
        estimates inside its query. The reply's ``samples`` and ``stream``
        say which samples it covers.
        """
        tag = sess.tag()                 # read before building: the cache is never staler
        cached = sess.reply_cache
        if cached is not None and (cached[0] == tag or
                                   (max_age > 0.0 and time.monotonic() - cached[2] <= max_age)):
            return cached[1]
        payload = zenoh.ZBytes(wire.encode(self.estimate_body(sess)))
        sess.reply_cache = (tag, payload, time.monotonic())
        return payload

    def estimate_body(self, sess: Session, history: int = 0) -> dict[str, Any]:
        est = sess.current_estimate()
        hist = None
        if history > 0:
            with sess.lock:
                hist = list(sess.history)[-history:]
        body = {"v": wire.VERSION, "name": sess.name, "kind": sess.kind,
                "daemon": self.cfg.id, "time": time.time(), "estimate": est}
        if hist is not None:
            body["history"] = hist
        return body


def _param(params: Any, name: str) -> Any:
    """A query parameter's raw value, or None when it is absent or empty."""
    try:
        value = params.get(name)
    except Exception:
        return None
    return None if value in (None, "") else value


def _float_param(params: Any, name: str, default: float, limit: float) -> float:
    value = _param(params, name)
    if value is None:
        return default
    try:
        x = float(value)
    except ValueError:
        x = math.nan
    if not 0.0 <= x <= limit:
        raise DaemonError("bad_parameter",
                          f"{name} must be a number of seconds in [0, {limit:g}], got {value!r}")
    return x


def _int_param(params: Any, name: str, default: int) -> int:
    value = _param(params, name)
    if value is None:
        return default
    try:
        return max(0, int(value))
    except ValueError:
        raise DaemonError("bad_parameter", f"{name} must be an integer, got {value!r}") from None
