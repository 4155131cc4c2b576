"""``prime``: the batched solve of a chunk of sessions (service/prime.py).

It reads each session's inputs under that session's lock, solves with no lock
held, and stores an estimate only for a session that took no sample meanwhile.
"""

from __future__ import annotations

import numpy as np

from frisch import estimators
from frisch.estimators.static import bbrf_paper_rows
from frisch.service.prime import CHUNK, batched, pass_chunks, prime
from frisch.service.session import Session

BBRF = estimators.get("bbrf")


def _sessions(count: int) -> list[Session]:
    rng = np.random.default_rng(1)
    out = []
    for i in range(count):
        sess = Session(f"s{i}", BBRF(n=3, m=20))
        sess.ingest(bbrf_paper_rows(60 + 20 * i, rng, delta=0.3, noise=True, n=3), None, None)
        out.append(sess)
    return out


def test_the_batched_solve_holds_no_session_lock_and_a_late_sample_stays_stale(monkeypatch):
    sessions = _sessions(6)
    solve = BBRF.solve_batch.__func__
    seen = []

    def solving(cls, inputs):
        seen.append([s.lock.locked() for s in sessions])
        # a sample arrives for s2 while the chunk is solved (as the ingest worker would)
        sessions[2].ingest(bbrf_paper_rows(20, np.random.default_rng(5), delta=0.3,
                                           noise=True, n=3), None, None)
        return solve(cls, inputs)

    monkeypatch.setattr(BBRF, "solve_batch", classmethod(solving))
    prime(sessions)
    assert seen == [[False] * 6]
    stale = [s.estimate_is_stale() for s in sessions]
    assert stale == [False, False, True, False, False, False]
    monkeypatch.undo()
    for sess in sessions:       # cached or solved now: each is its own estimate() exactly
        fresh = BBRF.from_state(sess.estimator.state()).estimate()
        got = sess.current_estimate()
        assert {k: v for k, v in got.items() if k != "stream"} == fresh


def test_chunks_group_one_batched_kind_up_to_chunk():
    sessions = _sessions(2) * (CHUNK + 1) + [Session("r", estimators.create("rls", na=1, nb=1))]
    chunks = pass_chunks(sessions)
    assert [len(c) for c in chunks] == [CHUNK, CHUNK, 2, 1]
    assert batched(BBRF) and not batched(estimators.get("rls"))
