"""``holding``: several session locks, always taken in one order.

The ingest worker's stacked update and the publication pass's batched solve
each hold a chunk of session locks at once; given the chunks in opposite
orders, two threads must still never deadlock.
"""

from __future__ import annotations

import threading

from frisch import estimators
from frisch.service.session import Session, holding, holding_free


def test_opposite_orders_never_deadlock():
    sessions = [Session(f"s{i}", estimators.create("rls", na=1, nb=1)) for i in range(6)]
    done = []

    def work(chunk: list[Session]) -> None:
        for _ in range(3_000):
            with holding(chunk):
                pass
        done.append(True)

    threads = [threading.Thread(target=work, args=(sessions,), daemon=True),
               threading.Thread(target=work, args=(sessions[::-1],), daemon=True)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert done == [True, True]
    assert not any(s.lock.locked() for s in sessions)


def test_locks_are_released_when_the_body_raises():
    sessions = [Session(f"s{i}", estimators.create("rls", na=1, nb=1)) for i in range(3)]
    try:
        with holding(sessions):
            assert all(s.lock.locked() for s in sessions)
            raise RuntimeError("boom")
    except RuntimeError:
        pass
    assert not any(s.lock.locked() for s in sessions)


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
