"""Set-up helpers of ``frisch loadgen``: its error, session names and config, pipelined queries.

``resolve_config`` and ``session_names`` say what the run creates,
``assign`` which publisher process feeds which sessions, and ``pipelined``
sends the create and delete queries with a bounded number in flight.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import zenoh

from frisch import wire
from frisch.clients import Client


class LoadgenError(RuntimeError):
    pass


def pipelined(client: Client, items: list[tuple[str, bytes | None]], *, window: int,
              timeout: float) -> tuple[list[dict[str, Any]], list[str], float]:
    """Send queries with up to ``window`` outstanding; -> (ok replies, errors, seconds)."""
    z = client.z
    pending: deque = deque()
    ok: list[dict[str, Any]] = []
    errors: list[str] = []

    def finish(handler: Any) -> None:
        got = False
        for reply in handler:
            got = True
            if reply.ok is not None:
                ok.append(wire.decode(reply.ok.payload.to_bytes()))
            else:
                code, message = wire.decode_error(reply.err.payload.to_bytes())
                errors.append(f"{code}: {message}")
        if not got:
            errors.append("no_reply: no daemon answered")

    t0 = time.perf_counter()
    for key, payload in items:
        if len(pending) >= window:
            finish(pending.popleft())
        pending.append(z.get(key, payload=payload, timeout=timeout,
                             consolidation=zenoh.ConsolidationMode.NONE))
    while pending:
        finish(pending.popleft())
    return ok, errors, time.perf_counter() - t0


def resolve_config(kind: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """The kind's example config with ``--set`` values on top."""
    from frisch import estimators

    cls = estimators.get(kind)
    try:
        base = dict(cls.example_config())
    except NotImplementedError:
        base = {}
    base.update(overrides)
    return base


def session_names(name_prefix: str, n: int) -> list[str]:
    width = max(5, len(str(n - 1)))
    return [f"{name_prefix}/s{i:0{width}d}" for i in range(n)]


def assign(names: list[str], publishers: int) -> list[list[str]]:
    """Sessions per publisher: a partition, or one session each when there are fewer."""
    if publishers <= len(names):
        return [names[k::publishers] for k in range(publishers)]
    return [[names[k % len(names)]] for k in range(publishers)]
