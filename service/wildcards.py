"""The exact replies of repeated wildcard ``@estimate`` queries, kept current by the journal.

A monitor polls the same subtree again and again, and between two polls
only some of its sessions change. For each wildcard key expression asked for
exact replies (no ``max_age``), :class:`WildcardReplies` keeps the list of
cached replies (:class:`.replies.CachedReply`, one per matching session, in
the match's order) and the :attr:`.journal.ChangeJournal.cursor` it read before
it last checked them. The next query takes the sessions noted in the journal
since then, checks only those that this wildcard matches
(:func:`.replies.cached_replies`: their cached reply, or a batched solve and
a new one), and answers with the list. Every other session has not changed
since its reply was checked, so its reply is still exact.

A query of 1 000 sessions where five changed checks five, not 1 000 (~0.85 ms
of cold-cache look-ups in a busy daemon, :mod:`.journal`). When the sessions
that match change (a create or a delete: :meth:`.Registry.matching_keys`
gives new lists), or more changes were noted since the cursor than the
wildcard has sessions (or the journal has forgotten some), all the sessions
are checked once, as before: reading the journal would cost more.
``max_age`` and ``history`` queries do not come here: a young cached reply
is good for ``max_age`` but not for an exact query.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

from .replies import CachedReply, cached_replies

if TYPE_CHECKING:
    from .journal import ChangeJournal
    from .session import Session

MAX_SETS = 64          # wildcard key expressions kept (then all are dropped, as the match cache)


class _Set:
    __slots__ = ("sessions", "replies", "cursor", "index")

    def __init__(self, sessions: list[Session], replies: list[CachedReply], cursor: int) -> None:
        self.sessions = sessions        # the registry's shared match list (identity = generation)
        self.replies = replies
        self.cursor = cursor
        self.index: dict[str, int] | None = None    # name -> position, at the first refresh


class WildcardReplies:
    """Exact cached replies of the wildcards asked so far, refreshed from ``journal``."""

    def __init__(self, journal: ChangeJournal, daemon_id: str, max_sets: int = MAX_SETS) -> None:
        self._journal = journal
        self._daemon_id = daemon_id
        self._max_sets = max_sets
        self._sets: dict[str, _Set] = {}
        self._lock = threading.Lock()    # one refresh at a time (handlers on several threads)
        self.builds = 0       # full checks: a new wildcard or match, more changes than sessions
        self.refreshes = 0    # queries answered by checking the journal's sessions only
        self.checked = 0      # sessions checked by those refreshes

    def exact(self, key_expr: str, sessions: list[Session], max_age: float = 0.0
              ) -> list[CachedReply] | None:
        """An exact cached reply of each of ``sessions``, the match of ``key_expr``
        (:meth:`.Registry.matching_keys`, whose shared list tells a changed match);
        None (not kept here) for fewer than two sessions or with ``max_age``."""
        if max_age > 0.0 or len(sessions) < 2:
            return None
        with self._lock:
            found = self._sets.get(key_expr)
            # more changes noted than the wildcard has sessions (busy sessions, rare
            # polls): reading them would cost more than the full check below
            if (found is not None and found.sessions is sessions
                    and self._journal.cursor - found.cursor <= len(sessions)):
                cursor, changed = self._journal.since(found.cursor)
                if changed is not None:
                    self._refresh(found, changed)
                    found.cursor = cursor
                    return list(found.replies)
            cursor = self._journal.cursor          # before the check: later changes count
            replies = cached_replies(sessions, self._daemon_id)
            if len(self._sets) >= self._max_sets and key_expr not in self._sets:
                self._sets.clear()
            self._sets[key_expr] = _Set(sessions, replies, cursor)
            self.builds += 1
            return list(replies)

    def _refresh(self, found: _Set, changed: list[str]) -> None:
        self.refreshes += 1
        if not changed:
            return
        index = found.index
        if index is None:
            index = found.index = {s.name: i for i, s in enumerate(found.sessions)}
        hits = sorted({i for name in changed if (i := index.get(name)) is not None})
        if not hits:
            return
        sessions = found.sessions
        fresh = cached_replies([sessions[i] for i in hits], self._daemon_id)
        replies = found.replies
        for i, reply in zip(hits, fresh, strict=True):
            replies[i] = reply
        self.checked += len(hits)

    def status(self) -> dict[str, int]:
        """The ``wildcards`` figures of the daemon's status (``queries`` part)."""
        return {"sets": len(self._sets), "builds": self.builds, "refreshes": self.refreshes,
                "checked": self.checked}
