"""The ``--baseline`` receiver: a count-only zenoh subscriber in its own process.

It listens like a daemon does (peer mode on a loopback endpoint), declares one
wildcard subscriber on ``<prefix>/**/@samples`` whose Python callback only
counts, and answers ``("count",)`` on its pipe with the number of messages
received so far. This is the raw zenoh-python figure the service is compared
with: same publishers, same pattern, same machine, same run.

With ``spec["query_key"]`` (and ``spec["subscribe"]`` false: the raw
queryable process of the baseline) it declares one queryable on that key
expression, the raw analogue of the daemon's estimate queryable: it answers
every query with the ``(key, payload)`` replies it was given by a
``("serve", replies)`` message (the daemon's own replies, captured), one
``reply`` call each, from its Python callback; no replies before that.
"""

from __future__ import annotations

import time
from typing import Any

import zenoh

from frisch import wire
from frisch.clients import zenoh_config

from ._workers import worker_reporting


def sink_main(conn: Any, spec: dict[str, Any]) -> None:
    with worker_reporting(conn) as closing:
        session = zenoh.open(zenoh_config(mode="peer", listen=[spec["endpoint"]]))
        closing.append(session)
        count = [0]

        def on_sample(_sample: Any) -> None:
            count[0] += 1

        sub = None
        if spec.get("subscribe", True):
            sub = session.declare_subscriber(wire.channel_key(spec["prefix"], "**", "samples"),
                                             on_sample)
        replies: list[tuple[str, bytes]] = []
        queryable = None
        if spec.get("query_key"):
            def on_query(query: Any) -> None:
                with query:
                    for key, payload in replies:
                        query.reply(key, payload)

            queryable = session.declare_queryable(spec["query_key"], on_query)
        conn.send(("ready", {}))
        deadline = time.monotonic() + float(spec.get("lifetime", 900.0))
        while time.monotonic() < deadline:
            if not conn.poll(1.0):
                continue
            msg = conn.recv()
            if msg[0] == "count":
                conn.send(("count", count[0], time.monotonic()))
            elif msg[0] == "serve":
                replies[:] = [(str(k), bytes(p)) for k, p in msg[1]]
                conn.send(("serving", len(replies)))
            elif msg[0] == "close":
                break
        if sub is not None:
            sub.undeclare()
        if queryable is not None:
            queryable.undeclare()
