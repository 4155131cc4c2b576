"""Bad input and bad clients against a running frischd.

One real daemon (subprocess) gets more than 40 kinds of malformed input, each
sent once: every bad input must get its error code (a ``reply_err`` for
requests; the daemon's and the session's error counters for samples, which
have no reply), the daemon must stay up, and every other session's state must
be unchanged. A property test (hypothesis) then throws random payloads and
configs at the decoding and registry code in-process.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import msgpack
import numpy as np
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from frisch import estimators, wire
from frisch.clients.client import Client, FrischError
from frisch.service import DaemonError, Limits, Registry
from tests.e2e_support import running_daemon

KIND = "noisy-ar"
PAYLOAD_LIMIT = 65_536
ROWS_LIMIT = 1_000
TARGET = "fuzz/target"
BYSTANDERS = ("fuzz/quiet/a", "fuzz/quiet/b", "other/c")


def sample_msg(**fields: Any) -> bytes:
    return msgpack.packb({"v": 1, **fields}, use_bin_type=True)


GOOD_ROW = np.array([[0.5]])

# (description, raw payload, expected error code) — puts on TARGET's @samples
BAD_SAMPLES: list[tuple[str, bytes, str]] = [
    ("empty payload", b"", "bad_payload"),
    ("truncated msgpack", wire.encode_samples(np.ones((4, 1)), pub="z", seq=0)[:-7],
     "bad_payload"),
    ("garbage bytes", b"\xc1\xff\x00garbage", "bad_payload"),
    ("a list, not a map", msgpack.packb([1, 2, 3]), "bad_payload"),
    ("a bare integer", msgpack.packb(7), "bad_payload"),
    ("a string", msgpack.packb("rows"), "bad_payload"),
    ("schema version 99", sample_msg(v=99, rows=[[1.0]]), "bad_version"),
    ("pub is a number", sample_msg(pub=123, seq=0, rows=[[1.0]]), "bad_payload"),
    ("negative seq", sample_msg(pub="z", seq=-1, rows=[[1.0]]), "bad_payload"),
    ("seq is a string", sample_msg(pub="z", seq="0", rows=[[1.0]]), "bad_payload"),
    ("seq is a bool", sample_msg(pub="z", seq=True, rows=[[1.0]]), "bad_payload"),
    ("seq is a float", sample_msg(pub="z", seq=1.5, rows=[[1.0]]), "bad_payload"),
    ("neither data nor rows", sample_msg(pub="z", seq=0), "bad_payload"),
    ("unknown keys only", sample_msg(foo=1, bar=[1, 2]), "bad_payload"),
    ("shape of one number", sample_msg(shape=[1], data=b"\x00" * 8), "bad_shape"),
    ("shape of strings", sample_msg(shape=["a", "b"], data=b""), "bad_shape"),
    ("negative shape", sample_msg(shape=[-1, 1], data=b""), "bad_shape"),
    ("huge shape", sample_msg(shape=[10**12, 10**12], data=b"\x00" * 8), "too_many_rows"),
    ("too many columns", sample_msg(shape=[1, 10**6], data=b"\x00" * 8), "bad_shape"),
    ("data shorter than shape", sample_msg(shape=[2, 1], data=b"\x00" * 8), "bad_shape"),
    ("data is a string", sample_msg(shape=[1, 1], data="\x00" * 8), "bad_payload"),
    ("rows is a string", sample_msg(rows="1,2,3"), "bad_shape"),
    ("ragged rows", sample_msg(rows=[[1.0], [1.0, 2.0]]), "bad_shape"),
    ("rows of strings", sample_msg(rows=[["a"]]), "bad_shape"),
    ("rows one-dimensional", sample_msg(rows=[1.0, 2.0]), "bad_shape"),
    ("rows three-dimensional", sample_msg(rows=[[[1.0]]]), "bad_shape"),
    ("NaN row", wire.encode_samples([[math.nan]]), "non_finite"),
    ("Inf row", wire.encode_samples([[math.inf]]), "non_finite"),
    ("-Inf in list rows", sample_msg(rows=[[1.0], [-math.inf]]), "non_finite"),
    ("wrong width (2 columns)", wire.encode_samples(np.ones((3, 2))), "bad_width"),
    ("empty batch", wire.encode_samples(np.ones((0, 1))), "empty_batch"),
    ("too many rows", wire.encode_samples(np.ones((ROWS_LIMIT + 1, 1))), "too_many_rows"),
    ("oversized payload", sample_msg(rows=[[1.0]], pad=b"x" * (PAYLOAD_LIMIT + 10)),
     "too_large"),
]


def wait_for(pred, timeout: float = 10.0, what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def daemon_status(c: Client, daemon_id: str) -> dict[str, Any]:
    return c.request(wire.daemon_key("frisch", daemon_id, "status"))[0]


def comparable(reply: dict[str, Any]) -> dict[str, Any]:
    """An estimate reply without the parts that move with time or error counts."""
    est = dict(reply["estimate"])
    est.pop("stream", None)
    return {"kind": reply["kind"], "estimate": est}


def request_code(c: Client, key: str, payload: bytes | None, parameters: str = "") -> str:
    selector = f"{key}?{parameters}" if parameters else key
    replies = list(c.z.get(selector, payload=payload, timeout=5.0,
                           consolidation=zenoh.ConsolidationMode.NONE))
    assert len(replies) == 1, f"{key}: {len(replies)} replies"
    reply = replies[0]
    assert reply.ok is None, f"{key}: expected an error reply"
    code, message = wire.decode_error(reply.err.payload.to_bytes())
    assert message
    return code


def create_body(**fields: Any) -> bytes:
    return wire.encode({"v": 1, **fields})


def test_fuzz_running_daemon(tmp_path) -> None:
    args = ("--publish-interval", "0.05", "--limit", f"max_payload_bytes={PAYLOAD_LIMIT}",
            "--limit", f"max_rows_per_message={ROWS_LIMIT}", "--limit", "max_sessions=40",
            "--limit", "max_order=16")
    with running_daemon(*args, tmp_path=tmp_path) as (proc, c):
        rng = np.random.default_rng(7)
        sim = estimators.get(KIND).simulate
        for name in (TARGET, *BYSTANDERS):
            c.create(name, KIND, n=2)
            c.feed(name, sim({"n": 2}, 300, rng), batch=100)
        before = {n: comparable(r) for n, r in c.get("**").items()}
        stats_before = c.stats("**")
        assert set(before) == {TARGET, *BYSTANDERS}
        assert all(r["estimate"]["ready"] for r in before.values())

        # ---------------------------------------------------- bad samples
        pub = c.z.declare_publisher(wire.channel_key("frisch", TARGET, "samples"),
                                    congestion_control=zenoh.CongestionControl.BLOCK)
        seen_codes: dict[str, int] = {}
        for what, payload, code in BAD_SAMPLES:
            base = daemon_status(c, proc.id)
            pub.put(payload)
            st_now = wait_for(
                lambda b=base: (s := daemon_status(c, proc.id))["counters"]["errors"]
                > b["counters"]["errors"] and s, what=what)
            delta = {k: v - base["error_codes"].get(k, 0) for k, v in st_now["error_codes"].items()
                     if v != base["error_codes"].get(k, 0)}
            assert delta == {code: 1}, f"{what}: {delta}"
            seen_codes[code] = seen_codes.get(code, 0) + 1
        # samples for a session that does not exist (but that this daemon would own)
        base = daemon_status(c, proc.id)
        c.z.put(wire.channel_key("frisch", "fuzz/nobody", "samples"),
                wire.encode_samples(GOOD_ROW))
        wait_for(lambda: daemon_status(c, proc.id)["error_codes"].get("unknown_session", 0)
                 == base["error_codes"].get("unknown_session", 0) + 1, what="unknown_session")
        pub.undeclare()
        target_stats = c.stats(TARGET)[TARGET]["stream"]
        assert target_stats["error_codes"] == seen_codes
        assert target_stats["errors"] == len(BAD_SAMPLES)

        # ---------------------------------------------------- bad requests
        ck = lambda name, ch: wire.channel_key("frisch", name, ch)  # noqa: E731
        deep: dict[str, Any] = {}
        cur = deep
        for _ in range(12):
            cur["a"] = {}
            cur = cur["a"]
        bad_requests: list[tuple[str, str, bytes | None, str, str]] = [
            ("truncated msgpack", ck("fuzz/new", "create"), create_body(kind=KIND)[:-2], "",
             "bad_payload"),
            ("payload is a list", ck("fuzz/new", "create"), msgpack.packb([KIND]), "",
             "bad_payload"),
            ("payload is garbage", ck("fuzz/new", "create"), b"\xc1", "", "bad_payload"),
            ("no kind", ck("fuzz/new", "create"), create_body(config={}), "", "invalid_config"),
            ("kind is a number", ck("fuzz/new", "create"), create_body(kind=5), "",
             "invalid_config"),
            ("unknown kind", ck("fuzz/new", "create"), create_body(kind="nope"), "",
             "unknown_kind"),
            ("config is a list", ck("fuzz/new", "create"), create_body(kind=KIND, config=[1]), "",
             "invalid_config"),
            ("unknown config key", ck("fuzz/new", "create"),
             create_body(kind=KIND, config={"bogus": 1}), "", "invalid_config"),
            ("negative order", ck("fuzz/new", "create"),
             create_body(kind=KIND, config={"n": -3}), "", "invalid_config"),
            ("order is a string", ck("fuzz/new", "create"),
             create_body(kind=KIND, config={"n": "2"}), "", "invalid_config"),
            ("NaN order", ck("fuzz/new", "create"),
             create_body(kind=KIND, config={"n": math.nan}), "", "invalid_config"),
            ("huge order", ck("fuzz/new", "create"),
             create_body(kind=KIND, config={"n": 2, "q": 10**9}), "", "limit_exceeded"),
            ("huge width", ck("fuzz/new", "create"),
             create_body(kind=KIND, config={"n": 10**6}), "", "limit_exceeded"),
            ("huge window", ck("fuzz/new", "create"),
             create_body(kind=KIND, config={"m": 10**9}), "", "limit_exceeded"),
            ("huge nested int", ck("fuzz/new", "create"),
             create_body(kind=KIND, config={"x": [[10**15]]}), "", "limit_exceeded"),
            ("deeply nested config", ck("fuzz/new", "create"),
             create_body(kind=KIND, config=deep), "", "invalid_config"),
            ("schema version 2", ck("fuzz/new", "create"), wire.encode({"v": 2, "kind": KIND}),
             "", "bad_version"),
            ("oversized request", ck("fuzz/new", "create"),
             create_body(kind=KIND, pad=b"x" * (PAYLOAD_LIMIT + 10)), "", "too_large"),
            ("name already exists", ck(TARGET, "create"), create_body(kind=KIND), "", "exists"),
            ("invalid name", "frisch/fuzz/bad~name/@create", create_body(kind=KIND), "",
             "bad_name"),
            ("delete unknown", ck("fuzz/nobody", "delete"), None, "", "unknown_session"),
            ("reset unknown", ck("fuzz/nobody", "reset"), None, "", "unknown_session"),
            ("order is a bool", ck("fuzz/new", "create"),
             create_body(kind=KIND, config={"n": True}), "", "invalid_config"),
            ("history not a number", ck(TARGET, "estimate"), None, "history=lots",
             "bad_parameter"),
        ]
        for what, key, payload, params, code in bad_requests:
            got = request_code(c, key, payload, params)
            assert got == code, f"{what}: {got} != {code}"
        assert len(BAD_SAMPLES) + 1 + len(bad_requests) >= 40

        # ------------------------------------- bursts of creates and deletes
        results: list[str] = []
        lock = threading.Lock()

        def churn(worker: int) -> None:
            with Client(proc.endpoint) as wc:
                for i in range(25):
                    try:
                        if (i + worker) % 2 == 0:
                            wc.create("fuzz/churn", KIND, n=2)
                            outcome = "created"
                        else:
                            wc.delete("fuzz/churn")
                            outcome = "deleted"
                    except FrischError as exc:
                        outcome = exc.code
                    with lock:
                        results.append(outcome)

        threads = [threading.Thread(target=churn, args=(w,)) for w in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=60)
        assert len(results) == 75
        assert set(results) <= {"created", "deleted", "exists", "unknown_session"}
        exists_now = "fuzz/churn" in c.config("fuzz/churn")
        assert results.count("created") - results.count("deleted") == int(exists_now)
        # filling up to max_sessions is an error, not a crash
        made = 0
        code = None
        for i in range(60):
            try:
                c.create(f"fuzz/fill/{i}", KIND, n=2)
                made += 1
            except FrischError as exc:
                code = exc.code
                break
        assert code == "limit_exceeded"
        assert made == 40 - len(BYSTANDERS) - 1 - int(exists_now)

        # ----------------------------------------------------- afterwards
        assert proc.proc.poll() is None, "daemon died"
        after = c.get("**")
        for name in (TARGET, *BYSTANDERS):
            assert comparable(after[name]) == before[name], name
        stats_after = c.stats("**")
        for name in BYSTANDERS:
            assert stats_after[name]["stream"] == {**stats_before[name]["stream"],
                                                  "last_update":
                                                  stats_after[name]["stream"]["last_update"]}
        assert stats_after[TARGET]["samples"] == stats_before[TARGET]["samples"]
        # and the target still works
        c.feed(TARGET, sim({"n": 2}, 50, rng), batch=50)
        assert c.stats(TARGET)[TARGET]["samples"] == stats_before[TARGET]["samples"] + 50


# ------------------------------------------------------------ property tests
_scalars = st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1),
                     st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                     st.binary(max_size=64))
_values = st.recursive(_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=6), inner, max_size=5)),
    max_leaves=20)
_sample_maps = st.fixed_dictionaries({}, optional={
    "v": st.sampled_from([1, 1, 2, "1"]), "pub": st.one_of(st.text(max_size=5), _scalars),
    # msgpack packs integers in [-2**63, 2**64 - 1] only; beyond that packb raises
    # before the daemon ever sees a payload, so the strategy stops there.
    "seq": st.one_of(st.integers(-5, 2**64 - 1), _scalars),
    "shape": st.one_of(st.lists(st.integers(-3, 10**13), max_size=3), _values),
    "data": st.one_of(st.binary(max_size=80), _scalars),
    "rows": _values})


@settings(max_examples=150, deadline=None)
@given(st.one_of(st.binary(max_size=200), _sample_maps.map(msgpack.packb),
                 _values.map(lambda v: msgpack.packb(v, use_bin_type=True))))
def test_decode_samples_never_crashes(payload: bytes) -> None:
    try:
        rows, pub, seq = wire.decode_samples(payload, max_rows=1000, max_cols=64)
    except wire.WireError as exc:
        assert exc.code in {"bad_payload", "bad_version", "bad_shape", "too_many_rows",
                            "bad_seq"}
        return
    assert rows.dtype == np.float64 and rows.ndim == 2
    assert rows.shape[0] <= 1000 and rows.shape[1] <= 64
    assert pub is None or isinstance(pub, str)
    assert seq is None or (isinstance(seq, int) and 0 <= seq <= wire.MAX_SEQ - rows.shape[0])


_registry = Registry("frisch", ["**"], Limits(max_sessions=1000, max_order=16))
_registry.add("keep/me", KIND, {"n": 2})
_KEEP = _registry.get("keep/me").estimator.state()


@settings(max_examples=150, deadline=None)
@given(st.sampled_from([KIND, "frisch-coloured", "nope", ""]),
       st.one_of(st.dictionaries(st.sampled_from(["n", "q", "na", "nb", "l", "m", "x"]),
                                 _values, max_size=4), _values))
def test_random_configs_are_created_or_refused_cleanly(kind: str, config: Any) -> None:
    n_before = len(_registry)
    try:
        sess = _registry.add("prop/x", kind, config)
    except DaemonError as exc:
        assert exc.code in {"invalid_config", "unknown_kind", "limit_exceeded"}, exc.code
        assert len(_registry) == n_before
    else:
        assert sess.estimator.width >= 1
        _registry.remove("prop/x")
    kept = _registry.get("keep/me").estimator.state()
    assert wire.encode(kept) == wire.encode(_KEEP)
