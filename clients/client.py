"""Python client for frischd.

>>> from frisch.clients import Client
>>> with Client("tcp/127.0.0.1:7447") as c:            # doctest: +SKIP
...     c.create("plant/line-1", "bbrf", n=3, m=20)
...     c.feed("plant/line-1", rows)                   # returns when the daemon has every row
...     c.get("plant/**")                              # {name: estimate body}
"""

from __future__ import annotations

import queue
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import zenoh

from frisch import wire

from . import _zenoh
from ._zenoh import DEFAULT_ENDPOINT

__all__ = ["DEFAULT_ENDPOINT", "Client", "FrischError"]


class FrischError(Exception):
    """An error reply from a daemon (or no daemon answering): ``code`` + message."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


class Client:
    """Create, delete, reset, configure, feed, query and watch sessions."""

    def __init__(self, connect: str | list[str] | None = None, *, prefix: str = wire.DEFAULT_PREFIX,
                 timeout: float = 5.0, mode: str = "client",
                 zenoh_config: dict[str, Any] | None = None,
                 zenoh_config_file: str | None = None,
                 session: zenoh.Session | None = None) -> None:
        self.prefix = prefix
        self.timeout = timeout
        self._own = session is None
        self.z = session if session is not None else zenoh.open(
            _zenoh.zenoh_config(connect, mode=mode, extra=zenoh_config,
                                config_file=zenoh_config_file))
        self.pub_id = f"c-{uuid.uuid4().hex[:12]}"
        self._seq: dict[str, int] = {}
        self._publishers: dict[str, zenoh.Publisher] = {}

    # ------------------------------------------------------------ plumbing
    def close(self) -> None:
        for p in self._publishers.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self._publishers.clear()
        if self._own:
            self.z.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _key(self, name: str, channel: str) -> str:
        return wire.channel_key(self.prefix, name, channel)

    def request(self, key: str, body: dict[str, Any] | None = None, *,
                timeout: float | None = None, parameters: str = "") -> list[dict[str, Any]]:
        """All OK replies to a query; the first error reply raises :class:`FrischError`."""
        payload = wire.encode(body) if body is not None else None
        selector = f"{key}?{parameters}" if parameters else key
        replies = self.z.get(selector, payload=payload, timeout=timeout or self.timeout,
                             consolidation=zenoh.ConsolidationMode.NONE)
        ok: list[dict[str, Any]] = []
        err: FrischError | None = None
        for reply in replies:
            if reply.ok is not None:
                ok.append(wire.decode(reply.ok.payload.to_bytes()))
            elif err is None:
                err = FrischError(*wire.decode_error(reply.err.payload.to_bytes()))
        if err is not None and not ok:
            raise err
        return ok

    def _one(self, name: str, channel: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
        wire.check_name(name)
        replies = self.request(self._key(name, channel), body)
        if not replies:
            alive = self.alive()
            if not alive:
                raise FrischError("no_daemon", f"no daemon answered {channel} for {name!r}: "
                                               f"none is alive under {self.prefix}/")
            raise FrischError("not_owned", f"no daemon owns {name!r} ({len(alive)} alive: "
                                           f"{', '.join(alive)}; see their --owns), or access "
                                           f"control refused this client's {channel}")
        return replies[0]

    def alive(self, timeout: float = 1.0) -> list[str]:
        """Ids of the daemons whose liveliness token is up (``<prefix>/@daemon/<id>/alive``)."""
        head = f"{self.prefix}/@daemon/"
        ids = []
        for reply in self.z.liveliness().get(wire.daemon_key(self.prefix, "**", "alive"),
                                             timeout=timeout):
            if reply.ok is not None:
                key = str(reply.ok.key_expr)
                if key.startswith(head) and key.endswith("/alive"):
                    ids.append(key[len(head):-len("/alive")])
        return sorted(set(ids))

    # ------------------------------------------------------------ lifecycle
    def create(self, name: str, kind: str, *, exist_ok: bool = False, **config: Any
               ) -> dict[str, Any]:
        """Create a session; returns ``{name, kind, config (normalised), daemon}``."""
        return self._one(name, "create", {"v": wire.VERSION, "kind": kind, "config": config,
                                          "exist_ok": exist_ok})

    def delete(self, name: str) -> dict[str, Any]:
        return self._one(name, "delete", {"v": wire.VERSION})

    def reset(self, name: str) -> dict[str, Any]:
        return self._one(name, "reset", {"v": wire.VERSION})

    def config(self, keyexpr: str = "**") -> dict[str, dict[str, Any]]:
        """``{name: {kind, config, daemon, ...}}`` for every session matching ``keyexpr``."""
        return _one_per_name(self.request(self._key(keyexpr, "config")))

    def list(self, keyexpr: str = "**") -> dict[str, dict[str, Any]]:
        return self.config(keyexpr)

    def stats(self, keyexpr: str) -> dict[str, dict[str, Any]]:
        return _one_per_name(self.request(self._key(keyexpr, "stats")))

    def status(self) -> list[dict[str, Any]]:
        return self.request(wire.daemon_key(self.prefix, "*", "status"))

    # ------------------------------------------------------------ data
    def publisher(self, name: str) -> zenoh.Publisher:
        pub = self._publishers.get(name)
        if pub is None:
            wire.check_name(name)
            pub = self.z.declare_publisher(self._key(name, "samples"),
                                           congestion_control=zenoh.CongestionControl.BLOCK)
            self._publishers[name] = pub
        return pub

    def feed(self, name: str, rows: Any, *, batch: int = 1000, wait: bool = True,
             timeout: float | None = None, raw: bool = True) -> int:
        """Publish rows (BLOCK congestion control, sequence-numbered).

        With ``wait`` (default) returns only when the daemon has accounted for
        every row (accepted, rejected or duplicate), polling the session's
        counters; raises :class:`FrischError` on timeout or when the daemon
        rejected rows. Returns the number of rows sent.
        """
        arr = np.asarray(rows, dtype=np.float64)
        if arr.ndim == 1:      # one row; a single-column series must be passed as (N, 1)
            arr = arr.reshape(1, -1)
        pub = self.publisher(name)
        seq0 = self._seq.get(name, 0)
        seq = seq0
        for start in range(0, arr.shape[0], max(1, batch)):
            chunk = arr[start:start + batch]
            pub.put(wire.encode_samples(chunk, pub=self.pub_id, seq=seq, raw=raw))
            seq += chunk.shape[0]
        self._seq[name] = seq
        if wait:
            self.wait_for(name, seq, timeout=timeout)
        return arr.shape[0]

    def sent_rows(self, name: str) -> int:
        """Rows this client has published to ``name`` (the ``seq`` :meth:`wait_for` awaits)."""
        return self._seq.get(name, 0)

    def wait_for(self, name: str, seq: int, *, timeout: float | None = None) -> dict[str, Any]:
        """Block until the daemon's position for this client's stream reaches ``seq``."""
        deadline = time.monotonic() + (timeout if timeout is not None else
                                       max(self.timeout, 30.0))
        delay = 0.002
        while True:
            stats = self.stats(name).get(name)
            if stats is not None:
                pos = stats["stream"]["publishers"].get(self.pub_id, 0)
                if pos >= seq:
                    return stats
            if time.monotonic() > deadline:
                got = None if stats is None else stats["stream"]["publishers"].get(self.pub_id)
                raise FrischError("timeout", f"daemon has row {got} of {seq} for {name!r}")
            time.sleep(delay)
            delay = min(delay * 2, 0.1)

    def get(self, keyexpr: str, *, history: int = 0, max_age: float = 0.0,
            bundle: bool = False) -> dict[str, dict[str, Any]]:
        """``{name: {name, kind, estimate, [history]}}`` for every matching session.

        ``max_age > 0`` lets the daemon answer with an estimate built up to that
        many seconds ago (``?max_age=S``): much cheaper for a wildcard over many
        busy sessions; each body's ``time`` says when it was built. ``bundle``
        asks each daemon for one reply carrying all its matching sessions
        (``?bundle``; not with ``history``): the same bodies, far fewer replies.
        """
        params = ";".join(p for p in (f"history={history}" if history else "",
                                      f"max_age={max_age:g}" if max_age else "",
                                      "bundle" if bundle else "") if p)
        replies = self.request(self._key(keyexpr, "estimate"), parameters=params)
        if bundle:
            replies = [body for r in replies for body in r.get("estimates", {}).values()]
        return _one_per_name(replies)

    def estimate(self, name: str) -> dict[str, Any]:
        """The estimate dict of one session."""
        got = self.get(name)
        if name not in got:
            raise FrischError("unknown_session", f"no session {name!r} answered")
        return got[name]["estimate"]

    # ------------------------------------------------------------ watch
    def watch(self, keyexpr: str, callback: Callable[[dict[str, Any]], None] | None = None,
              *, stop: threading.Event | None = None, timeout: float | None = None
              ) -> Iterator[dict[str, Any]] | zenoh.Subscriber:
        """Estimate publications of every session matching ``keyexpr``.

        With ``callback`` returns the subscriber (undeclare it to stop); without,
        returns an iterator that ends when ``stop`` is set or after ``timeout``
        seconds without an update.
        """
        key = self._key(keyexpr, "estimate")
        if callback is not None:
            return self.z.declare_subscriber(
                key, lambda s: callback(wire.decode(s.payload.to_bytes())))
        return self._watch_iter(key, stop, timeout)

    def _watch_iter(self, key: str, stop: threading.Event | None,
                    timeout: float | None) -> Iterator[dict[str, Any]]:
        q: queue.Queue = queue.Queue(maxsize=10_000)

        def on_sample(s: zenoh.Sample) -> None:
            try:
                q.put_nowait(s.payload.to_bytes())
            except queue.Full:
                pass

        sub = self.z.declare_subscriber(key, on_sample)
        try:
            idle = 0.0
            while stop is None or not stop.is_set():
                try:
                    raw = q.get(timeout=0.2)
                except queue.Empty:
                    idle += 0.2
                    if timeout is not None and idle >= timeout:
                        return
                    continue
                idle = 0.0
                yield wire.decode(raw)
        finally:
            sub.undeclare()


def _progress(reply: dict[str, Any]) -> int:
    """Samples a reply has seen (stats: ``samples``; estimate: ``estimate.samples``)."""
    est = reply.get("estimate")
    value = est.get("samples") if isinstance(est, dict) else reply.get("samples")
    return value if isinstance(value, int) else -1


def _one_per_name(replies: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """One answer per session: active-active replicas both reply; keep the reply
    that has seen the most samples (the first one on a tie)."""
    out: dict[str, dict[str, Any]] = {}
    for r in replies:
        name = r.get("name")
        if not isinstance(name, str):
            continue
        best = out.get(name)
        if best is None or _progress(r) > _progress(best):
            out[name] = r
    return out
