"""The daemon's estimate-query path without a network: key matching and reply caches."""

from __future__ import annotations

import numpy as np

from frisch import estimators, wire
from frisch.service import Daemon, DaemonConfig, Limits, Registry
from frisch.service.replies import cached_replies, estimate_payload

NAMES = ("plant/a/x", "plant/a/y", "plant/b/x", "other/z")


def _daemon() -> Daemon:
    d = Daemon(DaemonConfig(listen=[], id="query-test"))
    for name in NAMES:
        d.registry.add(name, "bbrf", {"n": 3, "m": 20})
    return d


def _names(sessions) -> list[str]:
    return sorted(s.name for s in sessions)


def test_wildcard_matches_follow_creates_and_deletes():
    d = _daemon().registry
    key = "frisch/plant/**/@estimate"
    assert _names(d.matching(key, "estimate")) == ["plant/a/x", "plant/a/y", "plant/b/x"]
    assert _names(d.matching("frisch/*/a/*/@estimate", "estimate")) == ["plant/a/x", "plant/a/y"]
    assert _names(d.matching("frisch/**/@estimate", "estimate")) == [
        "other/z", "plant/a/x", "plant/a/y", "plant/b/x"]
    # the same key again is answered from the cache, and the cache follows the registry
    d.add("plant/c", "bbrf", {"n": 3, "m": 20})
    assert "plant/c" in _names(d.matching(key, "estimate"))
    assert len(d.matching("frisch/**/@estimate", "estimate")) == 5
    d.remove("plant/a/x")
    assert _names(d.matching(key, "estimate")) == ["plant/a/y", "plant/b/x", "plant/c"]
    assert _names(d.matching("frisch/*/a/*/@estimate", "estimate")) == ["plant/a/y"]
    # another channel on the same key expression is its own entry
    assert d.matching(key, "stats") is not d.matching(key, "estimate")


def test_matching_keys_are_the_sessions_keyexprs_cached_with_them():
    d = _daemon().registry
    key = "frisch/plant/**/@estimate"
    sessions, keys = d.matching_keys(key, "estimate")
    assert [str(k) for k in keys] == [f"frisch/{s.name}/@estimate" for s in sessions]
    assert keys == [d.keyexpr(s, "estimate") for s in sessions]
    again = d.matching_keys(key, "estimate")
    assert again[0] is sessions and again[1] is keys            # one lookup, no rebuild
    every, every_keys = d.matching_keys("frisch/**/@stats", "stats")
    assert [str(k) for k in every_keys] == [f"frisch/{s.name}/@stats" for s in every]
    one = d.matching_keys("frisch/plant/b/x/@estimate", "estimate")
    assert _names(one[0]) == ["plant/b/x"] and [str(k) for k in one[1]] == [
        "frisch/plant/b/x/@estimate"]
    assert d.matching_keys("frisch/plant/none/@estimate", "estimate") == ([], [])
    d.remove("plant/a/x")                 # the cache follows the registry, keys with it
    sessions, keys = d.matching_keys(key, "estimate")
    assert [str(k) for k in keys] == [f"frisch/{s.name}/@estimate" for s in sessions]
    assert "plant/a/x" not in _names(sessions)


def test_cached_replies_rebuild_exactly_the_changed_sessions():
    d = _daemon().registry
    sessions = d.matching("frisch/**/@estimate", "estimate")
    first = cached_replies(sessions, "query-test")
    assert [c is s.reply_cache for c, s in zip(first, sessions, strict=True)] == [True] * 4
    assert [a is b for a, b in zip(cached_replies(sessions, "query-test"), first,
                                   strict=True)] == [True] * 4             # all quiet
    rows = estimators.get("bbrf").simulate({"n": 3, "m": 20}, 40, np.random.default_rng(3))
    sessions[0].ingest(rows, "p", 0)                    # version and messages
    sessions[1].count_error("bad_width")                # messages and errors
    sessions[2].stream["errors"] += 1                   # errors alone
    second = cached_replies(sessions, "query-test")
    assert [a is b for a, b in zip(second, first, strict=True)] == [False, False, False, True]
    assert [c.tag for c in second] == [s.tag() for s in sessions]
    assert wire.decode(second[0].payload.to_bytes())["estimate"]["samples"] == 40
    # with max_age, a young reply is served although its session changed ...
    sessions[3].ingest(rows, "p", 0)
    young = cached_replies(sessions, "query-test", max_age=60.0)
    assert young[3] is second[3]
    # ... and an old one is not
    sessions[3].reply_cache = second[3]._replace(built=second[3].built - 120.0)
    old = cached_replies(sessions, "query-test", max_age=60.0)
    assert old[3] is not second[3] and old[3].tag == sessions[3].tag()
    assert [a is b for a, b in zip(old[:3], second[:3], strict=True)] == [True] * 3


def test_match_cache_is_bounded():
    d = Registry("frisch", ["**"], Limits(), match_cache_size=8)
    for name in NAMES:
        d.add(name, "bbrf", {"n": 3, "m": 20})
    for i in range(50):
        d.matching(f"frisch/plant/*/k{i}/**/@estimate", "estimate")
        assert 1 <= d.cached_matches <= 8
    assert _names(d.matching("frisch/plant/a/*/@estimate", "estimate")) == [
        "plant/a/x", "plant/a/y"]


def test_cached_reply_is_rebuilt_when_the_session_changes():
    sess = _daemon().registry.get("plant/a/x")
    first = estimate_payload(sess, "query-test")
    assert estimate_payload(sess, "query-test") is first          # quiet session: same bytes
    rows = estimators.get("bbrf").simulate({"n": 3, "m": 20}, 40, np.random.default_rng(3))
    accepted, err = sess.ingest(rows, "p", 0)
    assert (accepted, err) == (40, None)
    second = estimate_payload(sess, "query-test")
    assert second is not first
    body = wire.decode(second.to_bytes())
    assert body["name"] == "plant/a/x"
    assert body["estimate"]["samples"] == 40
    assert wire.decode(first.to_bytes())["estimate"]["samples"] == 0


class _Params(dict):
    """What ``query.parameters.get`` sees, without a network."""


class _Query:
    def __init__(self, key: str, params: str = "") -> None:
        self.key_expr = key
        self.parameters = _Params(p.split("=", 1) for p in params.split(";") if p)
        self.replies: list[tuple[str, bytes]] = []
        self.errors: list[dict] = []

    def __enter__(self) -> _Query:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def reply(self, key: object, payload: object, **_: object) -> None:
        data = payload.to_bytes() if hasattr(payload, "to_bytes") else payload
        self.replies.append((str(key), wire.decode(data)))

    def reply_err(self, payload: bytes, **_: object) -> None:
        self.errors.append(wire.decode(payload))


def _feed(d: Daemon, name: str, n: int, seq: int) -> None:
    rows = estimators.get("bbrf").simulate({"n": 3, "m": 20}, n, np.random.default_rng(seq))
    assert d.registry.get(name).ingest(rows, "p", seq) == (n, None)


def test_max_age_serves_a_recent_cached_estimate_and_says_what_it_covers():
    d = _daemon()
    _feed(d, "plant/a/x", 40, 0)
    q = _Query("frisch/plant/a/x/@estimate")
    d.queries.on_estimate(q)
    assert q.replies[0][1]["estimate"]["samples"] == 40
    _feed(d, "plant/a/x", 40, 40)
    # exact (the default): the new samples are in the reply
    q = _Query("frisch/plant/a/x/@estimate")
    d.queries.on_estimate(q)
    assert q.replies[0][1]["estimate"]["samples"] == 80
    _feed(d, "plant/a/x", 20, 80)
    # max_age: the reply built a moment ago is good enough, and it says it covers 80 rows
    q = _Query("frisch/plant/a/x/@estimate", "max_age=60")
    d.queries.on_estimate(q)
    assert q.replies[0][1]["estimate"]["samples"] == 80
    # an old cache is not: rebuilt
    sess = d.registry.get("plant/a/x")
    sess.reply_cache = sess.reply_cache._replace(built=sess.reply_cache.built - 120.0)
    q = _Query("frisch/plant/a/x/@estimate", "max_age=60")
    d.queries.on_estimate(q)
    assert q.replies[0][1]["estimate"]["samples"] == 100


def test_bad_max_age_is_a_clear_error():
    d = _daemon()
    for bad in ("abc", "-1", "nan", "1e9"):
        q = _Query("frisch/plant/**/@estimate", f"max_age={bad}")
        d.queries.on_estimate(q)
        assert q.replies == []
        assert [e["code"] for e in q.errors] == ["bad_parameter"], bad
        assert "max_age" in q.errors[0]["message"]


def test_bundle_is_one_reply_with_the_same_bodies():
    d = _daemon()
    for i, name in enumerate(NAMES):
        _feed(d, name, 40 + i, 0)
    per = _Query("frisch/plant/**/@estimate")
    d.queries.on_estimate(per)
    assert len(per.replies) == 3
    for params in ("bundle=", "bundle=true", "bundle=1;max_age=60"):
        q = _Query("frisch/plant/**/@estimate", params)
        d.queries.on_estimate(q)
        assert q.errors == [] and len(q.replies) == 1, params
        key, body = q.replies[0]
        assert key == "frisch/plant/**/@estimate"          # the query's own key expression
        assert (body["count"], body["v"], body["daemon"]) == (3, 1, "query-test")
        assert body["estimates"] == {b["name"]: b for _, b in per.replies}
    off = _Query("frisch/plant/**/@estimate", "bundle=false")
    d.queries.on_estimate(off)
    assert len(off.replies) == 3
    none = _Query("frisch/nobody/**/@estimate", "bundle=")
    d.queries.on_estimate(none)
    assert none.replies == [] and none.errors == []        # nothing matches: no reply at all
    for bad in ("bundle=maybe", "bundle=;history=2"):
        q = _Query("frisch/plant/**/@estimate", bad)
        d.queries.on_estimate(q)
        assert q.replies == [] and [e["code"] for e in q.errors] == ["bad_parameter"], bad


def test_bundle_follows_the_sessions_as_their_replies_do():
    """A bundle's pairs are rebuilt with each session's cached reply: an exact bundle has
    the new samples, a ``max_age`` one the reply that a per-session query got."""
    d = _daemon()
    for name in NAMES:
        _feed(d, name, 40, 0)

    def bundle(params: str = "") -> dict:
        q = _Query("frisch/plant/**/@estimate", ";".join(p for p in ("bundle=", params) if p))
        d.queries.on_estimate(q)
        assert q.errors == [] and len(q.replies) == 1
        return q.replies[0][1]["estimates"]

    assert {n: e["estimate"]["samples"] for n, e in bundle().items()} == {
        "plant/a/x": 40, "plant/a/y": 40, "plant/b/x": 40}
    _feed(d, "plant/a/y", 25, 40)
    young = bundle("max_age=60")                 # the cached replies are young enough
    assert young["plant/a/y"]["estimate"]["samples"] == 40
    exact = bundle()
    assert exact["plant/a/y"]["estimate"]["samples"] == 65
    assert exact["plant/a/x"] == young["plant/a/x"]          # unchanged: the same reply
    one = _Query("frisch/plant/a/y/@estimate")
    d.queries.on_estimate(one)
    assert one.replies[0][1] == exact["plant/a/y"]


def test_bundle_head_is_readable_without_the_bodies():
    """``count`` comes first, so a client reads it from the first bytes (a long daemon id
    comes after it)."""
    import msgpack

    from frisch.service.replies import estimate_bundle

    d = _daemon()
    sessions = d.registry.matching("frisch/**/@estimate", "estimate")
    payload, _enc = estimate_bundle(sessions, "a-daemon-id-" + "x" * 200)
    head = msgpack.Unpacker(raw=False)
    head.feed(payload[:16])
    assert head.read_map_header() == 4 and head.unpack() == "count"
    assert head.unpack() == len(NAMES)
    assert wire.decode(payload)["daemon"] == "a-daemon-id-" + "x" * 200


class _UrgentProbe(_Query):
    """Records, at each reply, whether the daemon's loops would wait for this handler."""

    def __init__(self, d: Daemon, key: str, params: str = "") -> None:
        super().__init__(key, params)
        self.d = d
        self.urgent: list[bool] = []

    def reply(self, key: object, payload: object, **kw: object) -> None:
        self.urgent.append(bool(self.d.queries.handoff._urgent))
        super().reply(key, payload, **kw)


def test_replies_for_many_sessions_are_urgent_and_one_sessions_reply_is_not():
    """A wildcard's solves and replies make the ingest worker and the publication passes
    wait at their next pause (each reply gives the GIL back: against a busy loop, 1 000
    replies took 0.3 s); a one-session query only makes them yield."""
    d = _daemon()
    for name in NAMES:
        _feed(d, name, 40, 0)
    for params in ("", "bundle=true"):
        many = _UrgentProbe(d, "frisch/plant/**/@estimate", params)
        d.queries.on_estimate(many)
        assert many.urgent and all(many.urgent)
        one = _UrgentProbe(d, "frisch/plant/a/x/@estimate", params)
        d.queries.on_estimate(one)
        assert one.urgent == [False]
    assert not d.queries.handoff._urgent
