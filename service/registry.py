"""The session registry: every session this daemon holds, its limits and counters.

One object owns the name -> session map, the index by samples key that the
ingest worker looks up for every message, the wildcard-match cache, the
daemon-wide counters and error counts, and the state-size accounting that the
limits bound. Everything else (ingest, queries, publisher, metrics,
snapshots) uses it through the methods below; they run on different threads,
so the map is only changed under :attr:`Registry.lock`.

>>> from frisch.service.config import Limits
>>> reg = Registry("frisch", ["plant/**"], Limits())
>>> sess = reg.add("plant/a", "frisch", {"n": 2})
>>> (len(reg), "plant/a" in reg, reg.get("plant/a") is sess)
(1, True, True)
>>> reg.by_samples_key("frisch/plant/a/@samples") is sess
True
>>> [s.name for s in reg.matching("frisch/plant/*/@estimate", "estimate")]
['plant/a']
>>> reg.owns("plant/b"), reg.owns("other/x")
(True, False)
>>> reg.count_error("bad_width"); reg.error_codes, reg.counters["errors"]
({'bad_width': 1}, 1)
>>> reg.remove("plant/a").name, len(reg), reg.state_bytes
('plant/a', 0, 0)
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Iterator, Sequence
from typing import Any

import zenoh

from frisch import estimators, wire

from .config import Limits
from .errors import DaemonError
from .journal import ChangeJournal
from .limits import check_config
from .session import BytePool, Session
from .sources import Sources, check_source, split_source

MATCH_CACHE_SIZE = 256     # distinct (key expression, channel) wildcard answers kept

COUNTERS = ("messages", "samples", "queries", "publications", "errors", "creates", "deletes",
            "not_owned")


class Registry:
    """Named sessions under ``prefix``, the names this daemon ``owns``, and its counters.

    ``counters`` (daemon-wide, as in the status reply) and ``error_codes``
    are plain dicts that the parts increment; errors go through
    :meth:`count_error` so the total and the per-code counts agree.
    """

    def __init__(self, prefix: str, owns: Sequence[str], limits: Limits, *,
                 history: int = 100, match_cache_size: int = MATCH_CACHE_SIZE) -> None:
        self.prefix = prefix
        self.limits = limits
        self.history = history
        self.counters: dict[str, Any] = dict.fromkeys(COUNTERS, 0)
        self.error_codes: dict[str, int] = {}
        self._owns = [zenoh.KeyExpr(f"{prefix}/{o}") for o in owns]
        self._owns_patterns = list(owns)
        self._sessions: dict[str, Session] = {}
        self._by_samples_key: dict[str, Session] = {}
        self._lock = threading.RLock()
        self._state_bytes = 0      # estimator state of all sessions, at creation
        self._generation = 0       # bumps on every add/remove: invalidates _match_cache
        self._match_cache: dict[tuple[str, str],
                                tuple[int, list[Session], list[zenoh.KeyExpr]]] = {}
        self._match_cache_size = match_cache_size
        #: every change to a session's estimate reply, in order (:mod:`.journal`)
        self.journal = ChangeJournal()
        # history rings of all sessions, counted with the state against max_total_state_bytes
        self.history_pool = BytePool(limits.max_total_state_bytes, lambda: self._state_bytes)
        # subscribers of the sessions fed from existing keys (``source``): service/sources.py
        self.sources = Sources(min(limits.max_channel_messages, 1024))

    # ------------------------------------------------------------------ reads
    @property
    def lock(self) -> threading.RLock:
        """Held while sessions are added or removed; hold it for several consistent reads."""
        return self._lock

    @property
    def state_bytes(self) -> int:
        """Estimator state of all sessions, as measured at their creation (limits)."""
        return self._state_bytes

    @property
    def cached_matches(self) -> int:
        """Wildcard answers held in the match cache (bounded by ``match_cache_size``)."""
        return len(self._match_cache)

    def __len__(self) -> int:
        return len(self._sessions)

    def __contains__(self, name: object) -> bool:
        return name in self._sessions

    def __iter__(self) -> Iterator[Session]:
        """The sessions at this moment (a copy: adds and removes do not disturb it)."""
        return iter(self.sessions())

    def sessions(self) -> list[Session]:
        with self._lock:
            return list(self._sessions.values())

    def names(self) -> list[str]:
        with self._lock:
            return list(self._sessions)

    def get(self, name: str) -> Session | None:
        return self._sessions.get(name)

    def by_samples_key(self, key: str) -> Session | None:
        """The session whose ``<prefix>/<name>/@samples`` is exactly ``key`` (ingest)."""
        return self._by_samples_key.get(key)

    def samples_keys(self) -> list[str]:
        """The key expressions the samples subscribers take: one per ``owns`` pattern.

        When two patterns intersect, a sample could match both subscribers and
        arrive twice, so then one wildcard over everything is used (the
        names not owned are dropped, as before).

        >>> Registry("frisch", ["plant-a/**", "plant-b/**"], Limits()).samples_keys()
        ['frisch/plant-a/**/@samples', 'frisch/plant-b/**/@samples']
        >>> Registry("frisch", ["plant/**", "plant/a"], Limits()).samples_keys()
        ['frisch/**/@samples']
        """
        owns = self._owns
        if any(a.intersects(b) for i, a in enumerate(owns) for b in owns[i + 1:]):
            return [wire.channel_key(self.prefix, "**", "samples")]
        return [wire.channel_key(self.prefix, o, "samples") for o in self._owns_patterns]

    def owns(self, name: str) -> bool:
        """Whether this daemon is responsible for the session name (``owns`` config)."""
        ke = zenoh.KeyExpr(f"{self.prefix}/{name}")
        return any(o.includes(ke) for o in self._owns)

    # ---------------------------------------------------------------- changes
    def add(self, name: str, kind: str, config: dict[str, Any]) -> Session:
        """Create a session (name, limits and config validated); raises DaemonError.

        ``source`` and ``source_format`` in ``config`` belong to the session
        (:mod:`.sources`): they are taken out before the estimator sees the config.
        """
        try:
            wire.check_name(name)
        except ValueError as exc:
            raise DaemonError("bad_name", str(exc)) from None
        check_config(config, self.limits)
        config, source = split_source(config, self.prefix)
        try:
            est = estimators.create(kind, **config)
        except estimators.EstimatorError as exc:
            raise DaemonError(exc.code, str(exc)) from None
        except TypeError as exc:
            raise DaemonError("invalid_config", str(exc)) from None
        if est.width > self.limits.max_width:
            raise DaemonError("limit_exceeded",
                              f"row width {est.width} exceeds max_width {self.limits.max_width}")
        return self.insert(name, est, source=source)

    def insert(self, name: str, est: estimators.Estimator, *,
               state_bytes: int | None = None, source: dict[str, str] | None = None) -> Session:
        """Hold an existing estimator as session ``name`` (creation, snapshot restore).

        ``source`` (``{source, source_format}``, checked again here) makes the
        session take the messages published on that key expression.
        """
        if source:
            source = check_source(source.get("source"), source.get("source_format"),
                                  self.prefix)
        lim = self.limits
        for module in type(est).preload:     # here, not in the ingest worker's first update
            importlib.import_module(module)
        # the kind's arrays only (state() would also copy the config: 10x slower)
        size = est.state_nbytes() if state_bytes is None else state_bytes
        if size > lim.max_state_bytes:
            raise DaemonError("limit_exceeded", f"estimator state of {size} bytes exceeds "
                                                f"max_state_bytes={lim.max_state_bytes}")
        with self._lock:
            if name in self._sessions:
                raise DaemonError("exists", f"session {name!r} exists")
            if len(self._sessions) >= lim.max_sessions:
                raise DaemonError("limit_exceeded",
                                  f"daemon holds max_sessions={lim.max_sessions} sessions")
            if self._state_bytes + size > lim.max_total_state_bytes:
                raise DaemonError("limit_exceeded",
                                  f"sessions hold {self._state_bytes} bytes of state; {size} "
                                  f"more exceeds max_total_state_bytes="
                                  f"{lim.max_total_state_bytes}")
            sess = Session(name, est, history=self.history,
                           max_publishers=lim.max_publishers_per_session)
            sess.state_bytes = size
            sess.history.bound(lim.max_state_bytes - size, self.history_pool)
            sess.source = source or None
            sess.on_change = self.journal.note
            self._state_bytes += size
            self._sessions[name] = sess
            self._generation += 1
            self._match_cache.clear()
            self._by_samples_key[wire.channel_key(self.prefix, name, "samples")] = sess
            self.counters["creates"] += 1
            if sess.source:
                self.sources.attach(name, sess.source["source"])
        return sess

    def remove(self, name: str) -> Session:
        """Forget session ``name``; raises DaemonError ``unknown_session``."""
        with self._lock:
            sess = self._sessions.pop(name, None)
            if sess is None:
                raise DaemonError("unknown_session", f"no session {name!r}")
            self._generation += 1
            self._match_cache.clear()       # and hold no reference to the deleted session
            self._by_samples_key.pop(wire.channel_key(self.prefix, name, "samples"), None)
            self._state_bytes -= sess.state_bytes
            self.counters["deletes"] += 1
            if sess.source:
                self.sources.detach(name, sess.source["source"])
        with sess.lock:                     # its history's bytes go back to history_pool
            sess.history.clear()
            sess.history.pool = None
        return sess

    # --------------------------------------------------------------- counters
    def count_error(self, code: str, count: int = 1) -> None:
        """``count`` more errors of ``code`` (daemon-wide: status and metrics)."""
        self.counters["errors"] += count
        self.error_codes[code] = self.error_codes.get(code, 0) + count

    # --------------------------------------------------------------- matching
    def matching(self, key_expr: str, channel: str) -> list[Session]:
        """Sessions whose ``<prefix>/<name>/@<channel>`` intersects ``key_expr``.

        A wildcard's answer is cached until a session is added or removed:
        monitors repeat the same subtree query, and 1000 ``intersects`` calls
        cost about 0.4 ms. The returned list is shared: do not modify it.
        """
        return self.matching_keys(key_expr, channel)[0]

    def matching_keys(self, key_expr: str, channel: str
                      ) -> tuple[list[Session], list[zenoh.KeyExpr]]:
        """:meth:`matching`, and the :meth:`keyexpr` of each session (the replies' keys).

        Both lists are cached together, so a repeated wildcard ``@estimate``
        query finds its 1 000 reply keys in one lookup (building them took
        ~0.1 ms a query). Shared lists: do not modify them.
        """
        found = wire.split_channel_key(self.prefix, key_expr)
        if found is not None and found[1] == channel and not any(c in found[0] for c in "*$"):
            s = self._sessions.get(found[0])
            return ([s], [self.keyexpr(s, channel)]) if s is not None else ([], [])
        with self._lock:
            generation = self._generation
            cached = self._match_cache.get((key_expr, channel))
            if cached is not None and cached[0] == generation:
                return cached[1], cached[2]
            candidates = list(self._sessions.values())
        if key_expr == wire.channel_key(self.prefix, "**", channel):
            out = candidates                            # every session: no matching needed
            keys = self.keyexprs(out, channel)
        else:
            qke = zenoh.KeyExpr(key_expr)
            pairs = [(s, k) for s in candidates
                     if qke.intersects(k := self.keyexpr(s, channel))]
            out, keys = [s for s, _ in pairs], [k for _, k in pairs]
        with self._lock:
            if generation == self._generation:
                if len(self._match_cache) >= self._match_cache_size:
                    self._match_cache.clear()
                self._match_cache[(key_expr, channel)] = (generation, out, keys)
        return out, keys

    def keyexprs(self, sessions: Sequence[Session], channel: str) -> list[zenoh.KeyExpr]:
        """:meth:`keyexpr` of each of ``sessions`` (a wildcard's reply keys)."""
        out = []
        for sess in sessions:
            ke = sess.keyexprs.get(channel)
            out.append(ke if ke is not None else self.keyexpr(sess, channel))
        return out

    def keyexpr(self, sess: Session, channel: str) -> zenoh.KeyExpr:
        """``<prefix>/<name>/@<channel>`` as a zenoh key expression, built once per session."""
        ke = sess.keyexprs.get(channel)
        if ke is None:
            ke = sess.keyexprs[channel] = zenoh.KeyExpr(
                wire.channel_key(self.prefix, sess.name, channel))
        return ke
