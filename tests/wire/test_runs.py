"""wire.parse_samples_run: a run of messages decoded at once, or None (parse one by one).

Every run it accepts must equal what parse_samples gives message by message;
everything it refuses must be left to parse_samples (None, never an error).
"""

from __future__ import annotations

import struct

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from frisch import wire

MAX_SEQ = wire.MAX_SEQ


def loadgen_layout(rows: np.ndarray, pub: str, seq: int) -> bytes:
    """The load generator's layout: seq last, as a uint64 (clients/loadgen/_publisher.py)."""
    pack = msgpack.packb
    return (b"\x85" + pack("v") + pack(1) + pack("pub") + pack(pub) + pack("shape")
            + pack(list(rows.shape)) + pack("data")
            + pack(np.ascontiguousarray(rows, "<f8").tobytes(), use_bin_type=True)
            + pack("seq") + b"\xcf" + struct.pack(">Q", seq))


def one_by_one(payloads: list[bytes]) -> tuple[np.ndarray, list[str | None], list[int | None]]:
    msgs = [wire.parse_samples(p) for p in payloads]
    return (np.concatenate([m.array() for m in msgs]), [m.pub for m in msgs],
            [m.seq for m in msgs])


def run_of(k: int, r: int = 2, c: int = 3, seq0: int = 0, pub: str = "p",
           encode=wire.encode_samples) -> tuple[list[bytes], np.ndarray]:
    rng = np.random.default_rng(k * 1000 + r * 10 + c)
    data = rng.standard_normal((k * r, c))
    if encode is wire.encode_samples:
        msgs = [encode(data[i * r:(i + 1) * r], pub=pub, seq=seq0 + i * r) for i in range(k)]
    else:
        msgs = [encode(data[i * r:(i + 1) * r], pub, seq0 + i * r) for i in range(k)]
    return msgs, data


@pytest.mark.parametrize("encode", [wire.encode_samples, loadgen_layout])
@pytest.mark.parametrize("seq0", [0, 5, 100, 250, 70_000, 2**40, MAX_SEQ - 40])
def test_run_equals_message_by_message(encode, seq0: int) -> None:
    msgs, data = run_of(10, r=2, c=3, seq0=seq0, encode=encode)
    run = wire.parse_samples_run(msgs)
    # 250..268 crosses 255 -> 256 (0xcc -> 0xcd): lengths differ, not one run; all others are
    assert (run is None) == (len({len(m) for m in msgs}) > 1)
    assert (run is None) == (encode is wire.encode_samples and seq0 == 250)
    if run is None:
        return
    rows, pubs, seqs = one_by_one(msgs)
    assert run.array().tolist() == rows.tolist() == data.tolist()
    assert (run.r, run.c, run.pub, run.seq, run.messages, run.step) == (20, 3, pubs[0], seqs[0],
                                                                      10, 2)


def test_rows_are_a_writable_copy() -> None:
    msgs, _ = run_of(4)
    rows = wire.parse_samples_run(msgs).array()
    rows[0, 0] = 123.0                           # the estimators may write to their input
    assert rows.flags.c_contiguous and rows.dtype == np.float64


def test_refusals_leave_it_to_parse_samples() -> None:
    msgs, data = run_of(6, r=2, c=3, seq0=10)
    refuse = {
        "one message": msgs[:1],
        "a gap": msgs[:2] + msgs[3:],
        "a replay": msgs[:3] + msgs[2:],
        "out of order": [msgs[1], msgs[0]] + msgs[2:],
        "another publisher": msgs[:3] + [wire.encode_samples(data[6:8], pub="q", seq=16)],
        "another width": msgs[:3] + [wire.encode_samples(np.ones((3, 2)), pub="p", seq=16)],
        "rows form": [wire.encode_samples(data[:2], pub="p", seq=0, raw=False),
                      wire.encode_samples(data[2:4], pub="p", seq=2, raw=False)],
        "no pub": [wire.encode_samples(data[:2]), wire.encode_samples(data[2:4])],
        "trailing byte": [m + b"\x00" for m in msgs],
        "version 2": [m.replace(b"\xa1v\x01", b"\xa1v\x02") for m in msgs],
        "a sixth key": [b"\x86" + m[1:] + b"\xa1x\x00" for m in msgs],
        "duplicate key": [m.replace(b"\xa3pub", b"\xa3seq", 1) for m in msgs],
        "bad utf-8 pub": [m.replace(b"\xa1p", b"\xa1\xff", 1) for m in msgs],
        "text": [b"1,2,3\n", b"4,5,6\n"],
        "empty": [b"", b""],
    }
    for why, payloads in refuse.items():
        assert wire.parse_samples_run(payloads) is None, why


def test_bounds_are_left_to_parse_samples() -> None:
    msgs, _ = run_of(3, r=4, c=3)
    assert wire.parse_samples_run(msgs, max_rows=3) is None       # too_many_rows
    assert wire.parse_samples_run(msgs, max_cols=2) is None       # bad_shape
    long = "x" * (wire.MAX_PUB_LENGTH + 1)
    assert wire.parse_samples_run(run_of(3, pub=long)[0]) is None
    assert wire.parse_samples_run(run_of(3, pub="x" * wire.MAX_PUB_LENGTH)[0]) is not None
    # the last message would pass MAX_SEQ: parse_samples says bad_seq for it
    late, _ = run_of(3, r=2, seq0=MAX_SEQ - 5, encode=loadgen_layout)
    assert wire.parse_samples_run(late) is None
    with pytest.raises(wire.WireError) as err:
        wire.parse_samples(late[-1])
    assert err.value.code == "bad_seq"
    # a uint64 seq that wraps to -1 as int64 must not pass for a consecutive one
    r = 2
    wrap = [loadgen_layout(np.ones((r, 3)), "p", 2**64 - 1), loadgen_layout(np.ones((r, 3)), "p",
                                                                            r - 1)]
    assert wire.parse_samples_run(wrap) is None


def test_fixint_run_that_widens_is_refused() -> None:
    # seq 126 is a fixint (1 byte); 0xcc with one byte after it is two: lengths differ.
    # Forge the same length: a fixint-marked run whose later value byte is >= 0x80.
    msgs, _ = run_of(2, r=1, c=3, seq0=126)
    assert wire.parse_samples_run(msgs) is not None               # 126, 127: both fixint
    bad = msgs[1].replace(b"\xa3seq\x7f", b"\xa3seq\x80")         # 0x80 is not a fixint
    assert wire.parse_samples_run([msgs[0], bad]) is None


@settings(max_examples=150, deadline=None)
@given(k=st.integers(2, 12), r=st.integers(1, 5), c=st.integers(1, 6),
       seq0=st.integers(0, 2**33), pub=st.text(min_size=0, max_size=40),
       loadgen=st.booleans(), flip=st.integers(0, 10_000))
def test_accepted_runs_match_parse_samples(k: int, r: int, c: int, seq0: int, pub: str,
                                           loadgen: bool, flip: int) -> None:
    """Any run accepted equals parse_samples per message; one flipped byte never fools it."""
    msgs, _ = run_of(k, r, c, seq0, pub, encode=loadgen_layout if loadgen else
                     wire.encode_samples)
    for payloads in (msgs, _flipped(msgs, flip)):
        run = wire.parse_samples_run(payloads)
        if run is None:
            continue
        rows, pubs, seqs = one_by_one(payloads)     # accepted => each parses, same numbers
        assert np.array_equal(run.array(), rows, equal_nan=True)
        assert len(set(pubs)) == 1 and run.pub == pubs[0] and run.seq == seqs[0]
        assert all(b - a == r for a, b in zip(seqs, seqs[1:], strict=False))


def _flipped(msgs: list[bytes], flip: int) -> list[bytes]:
    i = 1 + flip % (len(msgs) - 1)
    m = bytearray(msgs[i])
    m[flip % len(m)] ^= 1 + flip % 255
    return msgs[:i] + [bytes(m)] + msgs[i + 1:]


def test_pieces_split_a_run_back_into_messages() -> None:
    msgs, data = run_of(4, r=3, c=2, seq0=30)
    run = wire.parse_samples_run(msgs)
    pieces = run.pieces()
    assert [(p.r, p.seq) for p in pieces] == [(3, 30), (3, 33), (3, 36), (3, 39)]
    assert np.concatenate([p.array() for p in pieces]).tolist() == data.tolist()
    tail = run.tail(4)                      # the first message and one row of the second
    assert [(p.r, p.seq) for p in tail.pieces()] == [(2, 34), (3, 36), (3, 39)]
    assert np.concatenate([p.array() for p in tail.pieces()]).tolist() == data[4:].tolist()
