"""Which sessions changed, in order: the registry's change journal (their names).

Monitors ask the same wildcard ``@estimate`` query again and again (a subtree,
every few hundred ms). To answer one exactly, the daemon used to look at every
matching session's cached reply and compare its tag with the session's
(:func:`.replies.cached_replies`): ~0.45 ms for 1 000 quiet sessions offline,
~0.85 ms with cold caches, as in a busy daemon where the ingest pass has run
through other memory in between. Most of those sessions had not changed.

So every change to what a session's estimate reply says (rows applied, messages
or errors counted, a reset) is noted here once it is made: by the ingest
pass after each unit of work (:func:`.batches.apply_groups`, before it next
pauses for queries) and by the session's own methods otherwise
(:meth:`.Session.changed`). A reader keeps the :attr:`ChangeJournal.cursor`
it read before it last looked at its sessions, and :meth:`ChangeJournal.since`
gives the names noted after it (:mod:`.wildcards`). Names, not the sessions:
the journal must not keep a deleted session alive. A change is noted after
it is made, so a reader that gets a session from the journal sees the change;
a reader that looks while a change is made but not yet noted answers with the
state before it, and gets the session at its next look.

>>> j = ChangeJournal(size=4)
>>> start = j.cursor
>>> j.note(["a", "b"]); j.note(["a"])
>>> j.since(start)
(3, ['a', 'b', 'a'])
>>> j.since(3)
(3, [])
>>> j.note(["c", "d", "e"])
>>> j.since(start)[1] is None     # more changes than it keeps: look at everything
True
"""

from __future__ import annotations

import collections
import itertools
import threading
from collections.abc import Sequence

JOURNAL_SIZE = 1 << 16   # changes kept; a reader further behind looks at all its sessions


class ChangeJournal:
    """A bounded, ordered record of the names of the sessions whose estimate replies changed."""

    def __init__(self, size: int = JOURNAL_SIZE) -> None:
        self._lock = threading.Lock()    # the count and the entries move together
        self._entries: collections.deque[str] = collections.deque(maxlen=size)
        self._count = 0

    @property
    def cursor(self) -> int:
        """How many changes were noted so far (a reader's position)."""
        return self._count

    def note(self, names: Sequence[str]) -> None:
        """The sessions ``names`` changed (each once or more; call after the change)."""
        with self._lock:
            self._entries.extend(names)
            self._count += len(names)

    def since(self, cursor: int) -> tuple[int, list[str] | None]:
        """``(cursor now, the names noted after cursor, oldest first)``; None instead of
        the list when more were noted than the journal keeps."""
        with self._lock:
            count = self._count
            n = count - cursor
            if n > len(self._entries) or n < 0:
                return count, None
            changed = list(itertools.islice(reversed(self._entries), n))
        changed.reverse()
        return count, changed
