"""wire.decode_samples refuses hostile samples before decoding them (issue 14).

* ``seq`` is bounded: ``seq + rows <= MAX_SEQ = 2**53`` or ``bad_seq`` (finding 2:
  a ``seq`` of 2**64 - 1 made a session's counters unencodable);
* the rows form's shape is checked while unpacking, before any row is built
  (finding 8: 1 x 5 000 000 columns took seconds, then ``bad_width``);
* strings, booleans and nulls in rows are refused, never converted (finding 8);
* a publisher id is at most ``MAX_PUB_LENGTH`` characters (finding 7: 1 MiB ids
  were kept per session and repeated in every reply).
"""

from __future__ import annotations

import time

import msgpack
import numpy as np
import pytest

from frisch import wire


def pack(**fields) -> bytes:
    return msgpack.packb({"v": 1, **fields}, use_bin_type=True)


def raw(rows: np.ndarray, **fields) -> bytes:
    return pack(shape=list(rows.shape), data=np.ascontiguousarray(rows, "<f8").tobytes(),
                **fields)


ONE = np.ones((1, 1))
TWO = np.ones((2, 1))

REFUSED = [
    ("seq-2**64-1-raw", raw(ONE, pub="p", seq=2**64 - 1), "bad_seq"),
    ("seq-2**64-1-rows", pack(pub="p", seq=2**64 - 1, rows=[[1.0]]), "bad_seq"),
    ("seq-2**63-raw", raw(ONE, pub="p", seq=2**63), "bad_seq"),
    ("seq-2**53-raw", raw(ONE, pub="p", seq=2**53), "bad_seq"),
    ("seq-past-bound-by-rows", raw(TWO, pub="p", seq=2**53 - 1), "bad_seq"),
    ("seq-2**53-without-pub", pack(seq=2**53, rows=[[1.0]]), "bad_seq"),
    ("seq-negative", pack(pub="p", seq=-1, rows=[[1.0]]), "bad_payload"),
    ("seq-bool", pack(pub="p", seq=True, rows=[[1.0]]), "bad_payload"),
    ("pub-too-long", pack(pub="x" * (wire.MAX_PUB_LENGTH + 1), seq=0, rows=[[1.0]]),
     "bad_payload"),
    ("pub-1MiB", raw(ONE, pub="x" * 2**20, seq=0), "bad_payload"),
    ("rows-1x5000000", pack(rows=[[0.5] * 5_000_000]), "bad_shape"),
    ("rows-200000x1", pack(rows=[[0.5]] * 200_000), "bad_shape"),
    ("rows-1x300-over-cols", pack(rows=[[0.5] * 300]), "bad_shape"),
    ("rows-strings", pack(rows=[["1.5"]]), "bad_shape"),
    ("rows-numeric-strings-mixed", pack(rows=[[1.0, "2"]]), "bad_shape"),
    ("rows-booleans", pack(rows=[[True], [False]]), "bad_shape"),
    ("rows-bool-among-floats", pack(rows=[[1.0, True]]), "bad_shape"),
    ("rows-null", pack(rows=[[None]]), "bad_shape"),
    ("rows-map", pack(rows=[[{"a": 1}]]), "bad_shape"),
    ("rows-bytes", pack(rows=[[b"\x00" * 8]]), "bad_shape"),
    ("rows-ragged", pack(rows=[[1.0], [1.0, 2.0]]), "bad_shape"),
    ("rows-row-is-a-number", pack(rows=[[1.0], 2.0]), "bad_shape"),
]


@pytest.mark.parametrize("payload,code", [(p, c) for _, p, c in REFUSED],
                         ids=[i for i, _, _ in REFUSED])
def test_refused_with_a_code(payload: bytes, code: str) -> None:
    t0 = time.perf_counter()
    with pytest.raises(wire.WireError) as info:
        wire.decode_samples(payload, max_rows=100_000, max_cols=256)
    took = time.perf_counter() - t0
    assert info.value.code == code, info.value.message
    assert took < 0.1, f"refused after {took:.3f} s: decoded first"


def test_the_bound_itself_is_accepted() -> None:
    rows, pub, seq = wire.decode_samples(raw(ONE, pub="p", seq=wire.MAX_SEQ - 1))
    assert (rows.shape, pub, seq) == ((1, 1), "p", wire.MAX_SEQ - 1)
    rows, pub, seq = wire.decode_samples(pack(pub="q" * wire.MAX_PUB_LENGTH, seq=5,
                                              rows=[[1, 2.5], [3, -4]]))
    assert rows.dtype == np.float64 and rows.tolist() == [[1.0, 2.5], [3.0, -4.0]]
    assert wire.MAX_SEQ == 2**53
    # every position the daemon derives stays encodable
    assert msgpack.packb(wire.MAX_SEQ * 2048 - 1)


def test_integers_and_floats_in_rows_are_numbers() -> None:
    rows, _, _ = wire.decode_samples(pack(rows=[[1, 2**63], [0.5, -7]]))
    assert rows.tolist() == [[1.0, float(2**63)], [0.5, -7.0]]


def test_check_functions() -> None:
    assert wire.check_seq(None) is None and wire.check_seq(0, 10) == 0
    with pytest.raises(wire.WireError, match="MAX_SEQ"):
        wire.check_seq(wire.MAX_SEQ, 1)
    assert wire.check_pub(None) is None and wire.check_pub("c-1") == "c-1"
    assert wire.check_rows([[1.0, 2.0]] * 3, 10, 10) == (3, 2)
