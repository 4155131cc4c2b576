"""Exact wildcard replies kept current by the change journal (service/journal.py, wildcards.py)."""

from __future__ import annotations

import threading

import numpy as np

from frisch import estimators, wire
from frisch.service import Daemon, DaemonConfig
from frisch.service.journal import ChangeJournal
from frisch.service.replies import estimate_body, estimate_payload
from frisch.service.snapshot import apply_record
from frisch.service.wildcards import WildcardReplies

KEY = "frisch/w/**/@estimate"


def _daemon(n: int = 12) -> Daemon:
    d = Daemon(DaemonConfig(listen=[], id="wild-test"))
    for i in range(n):
        d.registry.add(f"w/s{i:02d}", "bbrf", {"n": 3, "m": 20})
    d.registry.add("other/x", "frisch", {"n": 3})          # not in the wildcard
    return d


def _rows(n: int, rng: np.random.Generator) -> np.ndarray:
    return estimators.get("bbrf").simulate({"n": 3, "m": 20}, n, rng)


def _exact(d: Daemon, wc: WildcardReplies) -> tuple[list, list]:
    sessions, _ = d.registry.matching_keys(KEY, "estimate")
    replies = wc.exact(KEY, sessions)
    assert replies is not None
    return sessions, replies


def _assert_current(sessions: list, replies: list) -> None:
    assert [c.tag for c in replies] == [s.tag() for s in sessions]
    for s, c in zip(sessions, replies, strict=True):
        body = wire.decode(c.payload.to_bytes())
        assert body["name"] == s.name          # and the estimate one built now would give
        assert body["estimate"] == wire.decode(wire.encode(estimate_body(s, "x")))["estimate"]


def test_every_way_a_session_changes_reaches_the_next_exact_wildcard():
    """Random changes of every kind between queries: each query's replies are at the
    sessions' current tags, and the queries after the first check only what changed."""
    d = _daemon()
    reg = d.registry
    wc = WildcardReplies(reg.journal, "wild-test")
    rng = np.random.default_rng(7)
    seqs: dict[str, int] = {}
    sessions, replies = _exact(d, wc)
    _assert_current(sessions, replies)
    queries = 1
    for step in range(120):
        names = [s.name for s in reg.matching(KEY, "estimate")]
        op = step % 8
        if op in (0, 1, 2):                          # samples through the ingest pass
            batch = []
            for name in rng.choice(names, size=3, replace=False):
                seq = seqs.get(name, 0)
                r = int(rng.integers(1, 30))
                batch.append((f"frisch/{name}/@samples",
                              wire.encode_samples(_rows(r, rng), pub="p", seq=seq)))
                seqs[name] = seq + r
            if op == 2:                              # and a bad message: an error counted
                batch.append((f"frisch/{names[0]}/@samples", b"\x92\x01"))
            d.ingest.process(batch)
        elif op == 3:
            reg.get(names[int(rng.integers(len(names)))]).count_error("bad_width")
        elif op == 4:
            reg.get(names[int(rng.integers(len(names)))]).reset()
        elif op == 5:                                # the publisher re-caches: no change
            estimate_payload(reg.get(names[1]), "wild-test")
        elif op == 6 and step % 24 == 6:             # the match itself changes
            if step % 48 == 6:
                reg.add(f"w/new{step}", "bbrf", {"n": 3, "m": 20})
            else:
                reg.remove(names[-1])
        elif op == 7:                                # a direct ingest (Session.ingest)
            sess = reg.get(names[2])
            rows = _rows(5, rng)
            sess.ingest(rows, "direct", seqs.get("direct" + sess.name, 0))
            seqs["direct" + sess.name] = seqs.get("direct" + sess.name, 0) + 5
        if step % 2:
            sessions, replies = _exact(d, wc)
            _assert_current(sessions, replies)
            queries += 1
    assert wc.builds == 1 + 5                        # the first query and each new match
    assert wc.refreshes == queries - wc.builds
    # the changed ones only (at most 7 between two queries here), not all 12 each time
    assert 0 < wc.checked <= 7 * wc.refreshes


def test_a_restored_session_is_noted():
    d = _daemon(3)
    wc = WildcardReplies(d.registry.journal, "wild-test")
    sessions, first = _exact(d, wc)
    apply_record(sessions[1], {"stream": {"messages": 9, "samples": 0}, "version": 4})
    sessions, replies = _exact(d, wc)
    _assert_current(sessions, replies)
    assert replies[1] is not first[1] and replies[0] is first[0]


def test_a_journal_that_forgot_is_a_full_check():
    d = _daemon(4)
    d.registry.journal = ChangeJournal(size=2)
    for s in d.registry.sessions():
        s.on_change = d.registry.journal.note
    wc = WildcardReplies(d.registry.journal, "wild-test")
    _exact(d, wc)
    rng = np.random.default_rng(2)
    d.ingest.process([(f"frisch/w/s{i:02d}/@samples", wire.encode_samples(_rows(20, rng)))
                      for i in range(4)])                # 4 changes, the journal keeps 2
    sessions, replies = _exact(d, wc)
    _assert_current(sessions, replies)
    assert (wc.builds, wc.refreshes) == (2, 0)


def test_one_session_and_max_age_are_not_kept():
    d = _daemon(3)
    wc = WildcardReplies(d.registry.journal, "wild-test")
    sessions, _ = d.registry.matching_keys(KEY, "estimate")
    assert wc.exact(KEY, sessions, max_age=0.5) is None
    assert wc.exact(KEY, sessions[:1]) is None
    assert wc.status() == {"sets": 0, "builds": 0, "refreshes": 0, "checked": 0}


def test_the_ingest_pass_notes_each_unit_before_its_next_pause():
    """At every pause of a pass (where queries are answered), each session the pass has
    updated so far is in the journal already."""
    d = _daemon(130)                                 # several stacked units of 64
    journal = d.registry.journal
    rng = np.random.default_rng(5)
    touched = [f"w/s{i:02d}" for i in range(0, 130, 2)] + ["other/x"]
    batch = [(f"frisch/{n}/@samples", wire.encode_samples(_rows(25, rng))) for n in touched]
    start = journal.cursor
    at_pauses: list[tuple[set[str], set[str]]] = []

    def pause() -> None:                             # the pass's pauses, observed
        noted = journal.since(start)[1]
        assert noted is not None
        updated = {s.name for s in d.registry.sessions() if s.version}
        at_pauses.append((updated, set(noted)))

    d.ingest._yield = pause
    d.ingest.process(batch)
    assert len(at_pauses) >= 3
    for updated, noted in at_pauses:
        assert updated <= noted
    assert any(updated for updated, _ in at_pauses)  # pauses between units, not only before
    _, noted = journal.since(start)
    assert sorted(set(noted)) == sorted(touched)
    assert all(type(n) is str for n in noted)     # names: no deleted session kept alive


def test_the_journal_counts_every_note_from_several_threads():
    j = ChangeJournal(size=1 << 16)
    start = j.cursor

    def work(tag: str) -> None:
        for i in range(2000):
            j.note([f"{tag}{i}"])

    threads = [threading.Thread(target=work, args=(t,)) for t in "abc"]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    count, noted = j.since(start)
    assert count == start + 6000 and noted is not None and len(noted) == 6000
    for tag in "abc":                                # each thread's notes in its order
        assert [x for x in noted if x[0] == tag] == [f"{tag}{i}" for i in range(2000)]


def test_more_changes_than_sessions_is_a_full_check_without_reading_the_journal():
    d = _daemon(4)
    wc = WildcardReplies(d.registry.journal, "wild-test")
    _exact(d, wc)
    d.registry.journal.note(["w/s00"] * 5)           # 5 notes for a wildcard of 4
    read = []
    since = d.registry.journal.since
    d.registry.journal.since = lambda c: read.append(c) or since(c)   # type: ignore[method-assign]
    d.registry.get("w/s00").count_error("bad_width")
    sessions, replies = _exact(d, wc)
    _assert_current(sessions, replies)
    assert (wc.builds, wc.refreshes, read) == (2, 0, [])
    d.registry.get("w/s01").count_error("bad_width")  # 1 change: read from the journal
    sessions, replies = _exact(d, wc)
    _assert_current(sessions, replies)
    assert (wc.builds, wc.refreshes, wc.checked, len(read)) == (2, 1, 1, 1)
