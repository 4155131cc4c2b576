"""``holding_free``: the ingest worker's stacked update takes only the free session locks.

It is the one place that holds several session locks at once; it never waits
for one while it holds others, so no deadlock can form (the batched solves of
``prime`` take one session lock at a time).
"""

from __future__ import annotations

from frisch import estimators
from frisch.service.session import Session, holding_free


def test_holding_free_takes_only_free_locks_and_never_waits():
    sessions = [Session(f"s{i}", estimators.create("rls", na=1, nb=1)) for i in range(4)]
    sessions[2].lock.acquire()                     # a query holds it
    try:
        with holding_free(sessions) as busy:
            assert busy == [sessions[2]]
            assert all(s.lock.locked() for s in sessions)
        assert [s.lock.locked() for s in sessions] == [False, False, True, False]
    finally:
        sessions[2].lock.release()
