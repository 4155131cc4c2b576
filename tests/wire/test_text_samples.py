"""JSON, CSV and raw float64 samples: the forms sensors send, and every bad-input rule."""

from __future__ import annotations

import numpy as np
import pytest

from frisch import wire

GOOD_JSON = [
    (b'{"rows": [[1, 2, 3], [4, 5, 6.5]]}', [[1, 2, 3], [4, 5, 6.5]], None, None),
    (b'{"rows": [[1, 2]], "pub": "s-1", "seq": 10}', [[1, 2]], "s-1", 10),
    (b'[[1e-3, -2]]', [[1e-3, -2]], None, None),
    (b' [1.5, 2.0, 0.3] ', [[1.5, 2.0, 0.3]], None, None),
    (b'{"v": 1, "rows": [0.5, 1]}', [[0.5, 1]], None, None),
]


@pytest.mark.parametrize(("payload", "rows", "pub", "seq"), GOOD_JSON)
def test_json_forms(payload: bytes, rows: list, pub: str | None, seq: int | None) -> None:
    arr, p, s = wire.decode_json_samples(payload)
    assert arr.dtype == np.float64 and arr.tolist() == rows and (p, s) == (pub, seq)


def test_json_scalar_only_where_allowed() -> None:
    assert wire.decode_json_samples(b"2.5", allow_scalar=True)[0].tolist() == [[2.5]]
    with pytest.raises(wire.WireError) as info:
        wire.decode_json_samples(b"2.5")
    assert info.value.code == "bad_payload"


def test_csv_forms() -> None:
    arr, pub, seq = wire.decode_csv_samples(b"1.5,2.0,0.3")
    assert arr.tolist() == [[1.5, 2.0, 0.3]] and pub is None and seq is None
    arr, _, _ = wire.decode_csv_samples(b" 1, -2e3 ,+.5\r\n4,5,6\r\n")
    assert arr.tolist() == [[1, -2000, 0.5], [4, 5, 6]]


BAD = [
    ("json", b'[[1, 2], [3]]', "bad_shape"),                       # ragged
    ("json", b'[[1, "x"]]', "bad_shape"),                          # text in a number field
    ("json", b'[[1, NaN]]', "non_finite"),                         # NaN written as text
    ("json", b'[[1, Infinity]]', "non_finite"),
    ("json", b'[[1, 1e400]]', "non_finite"),                       # huge number
    ("json", b'[[1, ' + b"9" * 400 + b']]', "non_finite"),         # huge integer
    ("json", b'\xef\xbb\xbf[[1, 2]]', "bad_payload"),              # a BOM
    ("json", b'[[1, 2]', "bad_payload"),                           # truncated
    ("json", b'[[true, 2]]', "bad_shape"),                         # booleans are not numbers
    ("json", b'[[null, 2]]', "bad_shape"),
    ("json", b'[]', "empty_batch"),
    ("json", b'[[]]', "bad_shape"),
    ("json", b'{"row": [[1]]}', "bad_payload"),                    # no 'rows'
    ("json", b'{"rows": [[1]], "seq": -1}', "bad_payload"),
    ("json", b'{"rows": [[1]], "pub": 7}', "bad_payload"),
    ("json", b'{"rows": [[1]], "v": 2}', "bad_version"),
    ("json", b'[' * 100_000 + b']' * 100_000, "bad_payload"),      # nested too deeply
    ("json", b'[[1, 2], 3]', "bad_shape"),
    ("json", b'"1,2"', "bad_payload"),
    ("json", b'\xff\xfe[', "bad_payload"),                         # not UTF-8
    ("csv", b"1,2\n3", "bad_shape"),                               # ragged
    ("csv", b"1,abc", "bad_shape"),                                # text in a number field
    ("csv", b"1,2\n\n3,4", "bad_shape"),                           # an empty line
    ("csv", b"1,nan", "non_finite"),                               # NaN written as text
    ("csv", b"1,-Infinity", "non_finite"),
    ("csv", b"1,1e999", "non_finite"),                             # huge number
    ("csv", b"\xef\xbb\xbf1,2", "bad_payload"),                    # a BOM
    ("csv", b'"1","2"', "bad_shape"),                              # quoted fields
    ("csv", b"1,,2", "bad_shape"),                                 # an empty field
    ("csv", b"1_000,2", "bad_shape"),                              # Python-only digit groups
    ("csv", b"1.2.3,4", "bad_shape"),
    ("csv", b"", "empty_batch"),
    ("csv", b"\n", "empty_batch"),
    ("csv", b"1;2", "bad_shape"),                                  # wrong separator
    ("csv", b"1," * 5000 + b"1", "bad_shape"),                     # too many columns
    ("csv", b"1\n" * 100_001, "too_many_rows"),
    ("csv", b"\xc3\x28", "bad_payload"),                           # not UTF-8
]


@pytest.mark.parametrize(("form", "payload", "code"), BAD,
                         ids=[f"{f}-{i}-{c}" for i, (f, _, c) in enumerate(BAD)])
def test_bad_text_samples_get_their_code(form: str, payload: bytes, code: str) -> None:
    decode = wire.decode_json_samples if form == "json" else wire.decode_csv_samples
    with pytest.raises(wire.WireError) as info:
        decode(payload)
    assert info.value.code == code, info.value.message


def test_wide_csv_refused_before_splitting() -> None:
    # the 1 x 5 000 000 case: refused on the first line's comma count
    payload = b"0," * 5_000_000 + b"0"
    with pytest.raises(wire.WireError) as info:
        wire.decode_csv_samples(payload)
    assert info.value.code == "bad_shape" and "columns" in info.value.message


def test_f64() -> None:
    rows = np.arange(6.0).reshape(3, 2)
    assert np.array_equal(wire.decode_f64_samples(rows.tobytes(), 2), rows)
    for payload, width, code in [(b"\0" * 12, 2, "bad_shape"), (b"", 2, "empty_batch"),
                                 (b"\0" * 16, 0, "bad_shape")]:
        with pytest.raises(wire.WireError) as info:
            wire.decode_f64_samples(payload, width)
        assert info.value.code == code


@pytest.mark.parametrize(("payload", "encoding", "form"), [
    (wire.encode_samples([[1.0, 2.0]]), None, "msgpack"),
    (wire.encode_samples([[1.0, 2.0]]), "text/csv", "msgpack"),    # a map is msgpack
    (b"[1, 2]", None, "json"),
    (b"  {\"rows\": []}", "zenoh/bytes", "json"),
    (b"1,2", None, "csv"),
    (b"1,2", "text/plain", "csv"),
    (b"[1,2]", "text/plain", "json"),
    (b"3", "application/json", "json"),
    (b"1,2", "text/csv;charset=utf-8", "csv"),
])
def test_sniff(payload: bytes, encoding: str | None, form: str) -> None:
    assert wire.sniff(payload, encoding) == form


def test_json_replies_and_selector_arguments() -> None:
    body = {"estimate": {"a": np.array([1.0, np.nan]), "n": np.int64(3), "ok": np.bool_(True)}}
    assert wire.encode_json(body) == b'{"estimate":{"a":[1.0,null],"n":3,"ok":true}}'
    with pytest.raises(wire.WireError) as info:
        wire.reply_format({"format": "xml"})
    assert info.value.code == "bad_parameter"
    args = wire.selector_arguments({"kind": "bbrf", "n": "3", "m": "20", "format": "json",
                                    "lam": "0.5", "owns": "[1, 2]", "x": ""})
    assert args == {"kind": "bbrf", "n": 3, "m": 20, "lam": 0.5, "owns": [1, 2], "x": ""}
