"""Hostile inputs against one shared daemon: seq, rows, requests, extreme rows, memory, replay."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest

from tests.e2e.hostile.harness import (
    MAX_SEQ,
    PREFIX,
    STATE_LIMIT,
    Hostile,
    all_replies_ok,
    get,
    guarded,
    pack,
    put_and_observe,
    samples_raw,
    samples_rows,
    simulate,
)


# ====================================================================== seq (finding 2)
def _seq_cases() -> list[tuple[str, list[bytes], dict[str, int]]]:
    one = np.array([[0.25]])
    two = np.array([[0.25], [0.5]])
    return [
        ("seq-2**64-1-raw", [samples_raw(one, pub="x", seq=2**64 - 1)], {"bad_seq": 1}),
        ("seq-2**64-1-rows", [samples_rows([[0.25]], pub="x", seq=2**64 - 1)], {"bad_seq": 1}),
        ("seq-2**63-raw", [samples_raw(one, pub="x", seq=2**63)], {"bad_seq": 1}),
        ("seq-2**63-two-publishers", [samples_raw(one, pub="a", seq=2**63),
                                      samples_raw(one, pub="b", seq=2**63)], {"bad_seq": 2}),
        ("seq-2**53-raw", [samples_raw(one, pub="x", seq=MAX_SEQ)], {"bad_seq": 1}),
        ("seq-rows-cross-the-bound", [samples_raw(two, pub="x", seq=MAX_SEQ - 1)],
         {"bad_seq": 1}),
        ("seq-2**53-no-pub", [samples_rows([[0.25]], seq=MAX_SEQ)], {"bad_seq": 1}),
        ("seq-at-the-bound-accepted", [samples_raw(one, pub="x", seq=MAX_SEQ - 1)],
         {"accepted": 1}),
        ("seq-normal-then-2**64-1", [samples_raw(one, pub="x", seq=0),
                                     samples_raw(one, pub="x", seq=2**64 - 1)],
         {"accepted": 1, "bad_seq": 1}),
    ]


SEQ_CASES = _seq_cases()


@pytest.mark.parametrize("payloads,expected", [(p, e) for _, p, e in SEQ_CASES],
                         ids=[i for i, _, _ in SEQ_CASES])
def test_seq(hostile: Hostile, payloads: list[bytes], expected: dict[str, int]) -> None:
    name = hostile.fresh("seq")
    hostile.d.create(name, "noisy-ar", {"n": 2})
    try:
        with guarded(hostile) as info:
            got = put_and_observe(hostile, name, payloads)
            assert got == expected
            all_replies_ok(hostile, name, info)
            hostile.d.snapshot_record(name)         # every snapshot still works
    finally:
        hostile.d.delete(name)


def test_seq_many_fresh_publishers_cannot_overflow_counters(hostile: Hostile) -> None:
    """2100 publishers each starting just below the bound: ``missing`` adds up past 2**64."""
    name = hostile.fresh("seq-missing")
    hostile.d.create(name, "noisy-ar", {"n": 2})
    try:
        with guarded(hostile) as info:
            payloads = [samples_raw(np.array([[0.1 * (i % 7)]]), pub=f"p{i}", seq=MAX_SEQ - 1)
                        for i in range(2100)]
            got = put_and_observe(hostile, name, payloads, timeout=30.0)
            assert "internal" not in got
            all_replies_ok(hostile, name, info)
            hostile.d.snapshot_record(name)
    finally:
        hostile.d.delete(name)


# ====================================================================== rows (finding 8)
def _rows_cases() -> list[tuple[str, bytes, set[str]]]:
    one = np.array([[0.5]])
    return [
        ("rows-1x5000000", samples_rows([[0] * 5_000_000]), {"bad_shape"}),
        ("rows-200000x1", samples_rows([[0.5]] * 200_000), {"bad_shape", "too_many_rows"}),
        ("rows-strings", samples_rows([["1.5"]]), {"bad_shape", "bad_rows"}),
        ("rows-numeric-strings", samples_rows([["1"], ["2"], ["3"]]), {"bad_shape", "bad_rows"}),
        ("rows-booleans", samples_rows([[True], [False]]), {"bad_shape", "bad_rows"}),
        ("rows-bool-and-float", samples_rows([[True], [0.5]]), {"bad_shape", "bad_rows"}),
        ("rows-null", samples_rows([[None]]), {"bad_shape", "bad_rows"}),
        ("rows-map-value", samples_rows([[{"x": 1}]]), {"bad_shape", "bad_rows"}),
        ("rows-ragged", samples_rows([[1.0], [1.0, 2.0]]), {"bad_shape"}),
        ("rows-nan", samples_rows([[math.nan]]), {"non_finite"}),
        ("raw-inf", samples_raw(np.array([[math.inf]])), {"non_finite"}),
        ("raw-wrong-width", samples_raw(np.ones((3, 2))), {"bad_width"}),
        ("raw-huge-shape", pack({"v": 1, "shape": [10**12, 10**12], "data": b"\0" * 8}),
         {"too_many_rows"}),
        ("raw-shape-lies", pack({"v": 1, "shape": [4, 1], "data": b"\0" * 8}), {"bad_shape"}),
        ("raw-negative-shape", pack({"v": 1, "shape": [-1, 1], "data": b""}), {"bad_shape"}),
        ("garbage", b"\xc1\xff\x00garbage", {"bad_payload"}),
        ("empty-payload", b"", {"bad_payload"}),
        ("version-99", pack({"v": 99, "rows": [[1.0]]}), {"bad_version"}),
        ("pub-is-a-number", samples_raw(one, pub=5, seq=0), {"bad_payload"}),
        ("pub-1MiB-rows-form", samples_rows([[0.5]], pub="x" * 2**20, seq=0), {"bad_payload"}),
        ("pub-1MiB-raw-form", samples_raw(one, pub="y" * 2**20, seq=0), {"bad_payload"}),
        ("seq-float", samples_rows([[0.5]], pub="x", seq=1.5), {"bad_payload"}),
        ("empty-batch", samples_raw(np.ones((0, 1))), {"empty_batch"}),
    ]


ROWS_CASES = _rows_cases()


@pytest.mark.parametrize("payload,codes", [(p, c) for _, p, c in ROWS_CASES],
                         ids=[i for i, _, _ in ROWS_CASES])
def test_rows(hostile: Hostile, payload: bytes, codes: set[str]) -> None:
    name = hostile.fresh("rows")
    hostile.d.create(name, "noisy-ar", {"n": 2})
    try:
        with guarded(hostile) as info:
            t0 = time.monotonic()
            got = put_and_observe(hostile, name, [payload])
            took = time.monotonic() - t0
            assert len(got) == 1 and set(got) <= codes and list(got.values()) == [1], got
            assert took < 2.0, f"{took:.2f} s to refuse"
            all_replies_ok(hostile, name, info)
    finally:
        hostile.d.delete(name)


# ====================================================================== requests (finding 8)
def _request_cases() -> list[tuple[str, str, dict | None, str, str, bool]]:
    """(id, channel, body, parameters, expected code, on an existing session)"""
    k = "noisy-ar"
    return [
        ("history-negative", "estimate", None, "history=-1", "bad_parameter", True),
        ("history-not-a-number", "estimate", None, "history=lots", "bad_parameter", True),
        ("history-float", "estimate", None, "history=1.5", "bad_parameter", True),
        ("max-age-nan", "estimate", None, "max_age=nan", "bad_parameter", True),
        ("max-age-negative", "estimate", None, "max_age=-1", "bad_parameter", True),
        ("exist-ok-unknown-kind", "create", {"v": 1, "kind": "no-such-kind", "exist_ok": True},
         "", "unknown_kind", True),
        ("exist-ok-bad-config", "create",
         {"v": 1, "kind": k, "config": {"n": "two"}, "exist_ok": True}, "", "invalid_config",
         True),
        ("exist-ok-config-not-a-map", "create",
         {"v": 1, "kind": k, "config": [1], "exist_ok": True}, "", "invalid_config", True),
        ("exist-ok-other-config", "create",
         {"v": 1, "kind": k, "config": {"n": 3}, "exist_ok": True}, "", "exists", True),
        ("eiv-filter-sigma-yu-1e308", "create",
         {"v": 1, "kind": "eiv-filter", "config": {"alpha": [-0.5], "beta": [1.0, 0.5],
                                                  "sigma_u": 0.1, "sigma_y": 0.1,
                                                  "sigma_yu": 1e308}}, "", "invalid_config",
         False),
        ("eiv-filter-sigma-u-inf", "create",
         {"v": 1, "kind": "eiv-filter", "config": {"alpha": [-0.5], "beta": [1.0, 0.5],
                                                  "sigma_u": math.inf, "sigma_y": 0.1}}, "",
         "invalid_config", False),
        ("create-kind-missing", "create", {"v": 1}, "", "invalid_config", False),
        ("create-empty-payload", "create", None, "", "invalid_config", False),
        ("create-huge-order", "create", {"v": 1, "kind": k, "config": {"n": 10**9}}, "",
         "limit_exceeded", False),
        ("create-frisch-pair-n-32", "create", {"v": 1, "kind": "frisch-pair",
                                               "config": {"n": 32}}, "", "limit_exceeded",
         False),
        ("reset-unknown", "reset", None, "", "unknown_session", False),
        ("delete-unknown", "delete", None, "", "unknown_session", False),
    ]


REQUEST_CASES = _request_cases()


@pytest.mark.parametrize("channel,body,params,code,existing",
                         [c[1:] for c in REQUEST_CASES], ids=[c[0] for c in REQUEST_CASES])
def test_request(hostile: Hostile, channel: str, body: dict | None, params: str, code: str,
                 existing: bool) -> None:
    name = hostile.fresh("req")
    if existing:
        hostile.d.create(name, "noisy-ar", {"n": 2})
        hostile.d.feed(name, simulate("noisy-ar", {"n": 2}, 50, 3))
    try:
        with guarded(hostile) as info:
            replies = hostile.d.request(name, channel, body, params)
            info["max_reply"] = max([0, *(len(r.payload) for r in replies)])
            assert [r.code for r in replies] == [code], [r.payload[:300] for r in replies]
    finally:
        hostile.d.delete(name)


def test_request_bad_name(hostile: Hostile) -> None:
    assert hostile.d.z is not None
    with guarded(hostile):
        replies = get(hostile.d.z, f"{PREFIX}/h/bad~name/@create",
                      pack({"v": 1, "kind": "noisy-ar"}))
        assert [r.code for r in replies] == ["bad_name"]


# ====================================================================== extreme rows (4)
EXTREME_KINDS: dict[str, dict[str, Any]] = {
    "blind-fir": {"n": 2}, "frisch-pair": {"n": 3}, "noisy-ar": {"n": 2},
    "rls": {"na": 1, "nb": 1}, "rfs": {"na": 1, "nb": 1},
    "eiv-filter": {"alpha": [-0.5], "beta": [1.0, 0.5], "sigma_u": 0.1, "sigma_y": 0.1},
    "frisch": {"n": 3}, "bbrf": {"n": 3}, "rafs": {"na": 1, "nb": 1},
    "frisch-dynamic": {"na": 1, "nb": 1}, "frisch-coloured": {}, "rfs-coloured": {},
}
EXTREME_CASES = [(k, 1e200) for k in EXTREME_KINDS] + [("noisy-ar", -1e300), ("rls", 1e155),
                                                      ("blind-fir", 1e155)]


def _finite(obj: Any) -> bool:
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(_finite(v) for k, v in obj.items() if k != "stream")
    if isinstance(obj, list):
        return all(_finite(v) for v in obj)
    return True


@pytest.mark.parametrize("kind,value", EXTREME_CASES,
                         ids=[f"{k}-{v:g}" for k, v in EXTREME_CASES])
def test_extreme_finite_rows(hostile: Hostile, kind: str, value: float) -> None:
    config = EXTREME_KINDS[kind]
    name = hostile.fresh(f"extreme-{kind}")
    hostile.d.create(name, kind, config)
    good = simulate(kind, config, 600, 11)
    try:
        with guarded(hostile) as info:
            end = hostile.d.feed(name, good[:300])
            bad = good[:1].copy()
            bad[:, 1 if kind == "frisch-pair" else 0:] = value     # keep the group index
            got = put_and_observe(hostile, name, [samples_raw(bad, pub="feeder", seq=end)])
            assert set(got) <= {"degenerate", "bad_rows"} and len(got) == 1, got
            hostile.d.feed(name, good[300:], seq=end + 1)
            time.sleep(0.15)                                    # a publication pass or two
            all_replies_ok(hostile, name, info)
            body = hostile.d.request(name, "estimate")[0].body()
            est = body["estimate"]
            assert "non_finite" not in (est.get("flags") or []), est.get("flags")
            assert _finite(est), "an estimate with NaN/Inf after good rows"
            errors = hostile.d.stats(name)["stream"]["error_codes"]
            assert "internal" not in errors, errors
    finally:
        hostile.d.delete(name)


# ====================================================================== memory (finding 7)
def test_memory_publisher_ids_of_1MiB(hostile: Hostile) -> None:
    """64 publisher ids of 1 MiB each: refused, replies stay small, and nothing is kept.

    64 MiB of payload pass through zenoh's channel and the ingest worker, and the
    allocator keeps what it once held, so the first round may grow RSS by about the
    payload's size; the same round again must grow it by well under one round's 64 MiB
    (40 MiB: the allocator still moves; kept ids would add 64 MiB).
    """
    name = hostile.fresh("mem-pub")
    hostile.d.create(name, "noisy-ar", {"n": 2})
    try:
        for round_, limit in ((0, 2 * 64 * 2**20), (1, 40 * 2**20)):
            with guarded(hostile, rss_limit=limit) as info:
                payloads = [samples_raw(np.array([[0.5]]),
                                        pub=f"{round_}{i:03d}" + "x" * 2**20, seq=0)
                            for i in range(64)]
                got = put_and_observe(hostile, name, payloads, timeout=30.0)
                assert set(got) <= {"bad_payload", "limit_exceeded"}, got
                all_replies_ok(hostile, name, info)
                assert info["max_reply"] < 256 * 1024, f"reply of {info['max_reply']} bytes"
    finally:
        hostile.d.delete(name)


def test_memory_history_ring_is_counted(hostile: Hostile) -> None:
    """A wide ``frisch`` session publishes big estimates into its 100-deep history ring:
    the ring's bytes count against ``max_state_bytes`` (2 MB here).

    Twice, with a fresh session each time: the first round also pays what a daemon
    allocates once (a 128-wide solve's BLAS buffers, the kind's lazy imports: 46-50 MiB
    measured here, at the bound), so only the second round is held to
    ``RSS_GROWTH_LIMIT``; a ring that kept what it does not count would grow it again
    (five rounds measured 47.6, 15.3, 3.1, 1.2 and 0.5 MiB: the allocator settles).
    """
    n = 128
    for round_, limit in ((0, 256 * 2**20), (1, 0)):
        name = hostile.fresh(f"mem-history-{round_}")
        try:
            with guarded(hostile, rss_limit=limit) as info:
                replies = hostile.d.request(name, "create", {"v": 1, "kind": "frisch",
                                                             "config": {"n": n}})
                if replies and replies[0].code == "limit_exceeded":
                    return                                   # refused up front: bounded too
                assert [r.code for r in replies] == ["ok"], [r.payload[:300] for r in replies]
                rows = simulate("frisch", {"n": n}, 2000, 5)
                seq = 0
                t_end = time.monotonic() + 4.0
                while time.monotonic() < t_end:                 # a new estimate every pass
                    chunk = rows[seq % 1900:seq % 1900 + 20]
                    hostile.d.put(name, samples_raw(chunk, pub="w", seq=seq))
                    seq += chunk.shape[0]
                    time.sleep(0.02)
                hist = hostile.d.request(name, "estimate", params="history=100", timeout=10.0)
                assert [r.code for r in hist] == ["ok"]
                size = len(hist[0].payload)
                assert size <= 1.25 * STATE_LIMIT, \
                    f"?history=100 reply of {size / 1e6:.1f} MB > max_state_bytes (2 MB)"
                info["max_reply"] = size
        finally:
            hostile.d.delete(name)


# ====================================================================== replay (finding 8)
def test_replay_after_64_rejected_zero_row_messages(hostile: Hostile) -> None:
    """64 zero-row messages with fresh pub ids must not evict a real publisher's
    position: its replay is then counted as duplicates, not applied twice."""
    name = hostile.fresh("replay")
    hostile.d.create(name, "noisy-ar", {"n": 2})
    rows = simulate("noisy-ar", {"n": 2}, 100, 9)
    try:
        with guarded(hostile):
            hostile.d.feed(name, rows, pub="real")
            applied = hostile.d.stats(name)["samples"]
            got = put_and_observe(hostile, name, [samples_raw(np.ones((0, 1)), pub=f"z{i}",
                                                              seq=0) for i in range(64)])
            assert got == {"empty_batch": 64}, got
            put_and_observe(hostile, name, [samples_raw(rows, pub="real", seq=0)])
            st = hostile.d.stats(name)
            assert st["samples"] == applied, "the replay was applied twice"
            assert st["stream"]["publishers"].get("real") == 100
    finally:
        hostile.d.delete(name)


