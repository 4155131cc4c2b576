"""Samples as sensors send them: JSON rows, CSV text lines and raw float64.

msgpack (:func:`frisch.wire.decode_samples`) stays the default and the fast
path; these forms exist so that a device or a generic zenoh tool that cannot
speak msgpack can feed a session. Each returns what ``decode_samples`` returns,
``(rows, pub, seq)`` with ``rows`` a 2-D float64 array, and refuses bad input
with a :class:`~frisch.wire.WireError` whose code is one of the wire format's:

=================  ==========================================================
``bad_payload``    not UTF-8, a byte-order mark, not JSON, wrong JSON types
``bad_shape``      ragged rows, text in a number field, an empty line,
                   too many columns, quoted fields
``non_finite``     ``NaN``/``Infinity`` written as text, numbers beyond float64
``too_many_rows``  more rows than the message limit
``empty_batch``    no row at all
=================  ==========================================================

JSON forms: ``{"rows": [[...], ...], "pub": "...", "seq": n}`` (``pub`` and
``seq`` optional, as in msgpack), ``[[...], ...]``, one row ``[...]``, and, where
the caller allows it (a ``source`` session of one column), a bare number.

CSV: one or more lines of comma-separated decimal numbers (``1.5,-2e-3,0``),
``\\n`` or ``\\r\\n`` line ends, one trailing line end allowed. No header, no
quotes: a file with those is what ``frisch feed --csv`` reads.

>>> from frisch import wire
>>> wire.decode_csv_samples(b"1.5,2,0.25\\n-1,0,3\\n")[0].tolist()
[[1.5, 2.0, 0.25], [-1.0, 0.0, 3.0]]
>>> rows, pub, seq = wire.decode_json_samples(b'{"rows": [[1, 2]], "pub": "s1", "seq": 7}')
>>> rows.tolist(), pub, seq
([[1.0, 2.0]], 's1', 7)
>>> wire.decode_json_samples(b"[1, NaN]")
Traceback (most recent call last):
...
frisch.wire.codec.WireError: NaN written as text in a row: not a finite number
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np

from .codec import VERSION, WireError
from .samples import MAX_COLS_DEFAULT, MAX_ROWS_DEFAULT, check_pub_seq

_BOM = b"\xef\xbb\xbf"
_CSV_CHARS = re.compile(rb"[0-9eE+\-.,\t \r\n]*")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NON_FINITE = {"nan", "+nan", "-nan", "inf", "+inf", "-inf", "infinity", "+infinity",
               "-infinity"}

#: msgpack's map markers (fixmap 0x80-0x8f, map16, map32): a payload starting with one
#: of these bytes is msgpack; no UTF-8 text starts with them.
MSGPACK_MAP_FIRST_BYTES = frozenset([*range(0x80, 0x90), 0xDE, 0xDF])


#: first visible bytes of untagged text samples: a JSON row or object, a number, NaN/Inf
_TEXT_START = frozenset(b"[{+-.0123456789NnIi")
_JSON_ENCODINGS = ("application/json", "text/json", "text/json5")


def _base_encoding(encoding: str | None) -> str:
    return (encoding or "").split(";", 1)[0].strip().lower()


def text_format(payload: bytes, encoding: str | None = None) -> str | None:
    """``"json"``/``"csv"`` for a samples payload to read as text, or None (msgpack).

    Called only for payloads that msgpack refused (the ingest fast path never
    looks at the encoding). A payload opening a msgpack map, or tagged
    ``application/msgpack``, stays msgpack. A JSON encoding means JSON,
    ``text/csv`` CSV, ``text/plain`` either (by content). An untagged payload
    is text only when it starts like text samples (a byte-order mark, or
    after blanks one of ``[{+-.``, a digit, ``N``/``I`` of NaN/Inf): other
    bytes keep msgpack's ``bad_payload``.

    >>> text_format(b"1.5,2"), text_format(b"[1]"), text_format(b"\\x93\\x01"), text_format(b"")
    ('csv', 'json', None, None)
    >>> text_format(b"x,y", "text/csv"), text_format(b"7", "application/json")
    ('csv', 'json')
    """
    if payload and payload[0] in MSGPACK_MAP_FIRST_BYTES:
        return None
    enc = _base_encoding(encoding)
    if enc in _JSON_ENCODINGS:
        return "json"
    if enc == "text/csv":
        return "csv"
    if enc == "application/msgpack":
        return None
    head = payload.lstrip(b" \t\r\n")[:1]
    if enc != "text/plain" and not payload.startswith(_BOM) and (
            not head or head[0] not in _TEXT_START):
        return None
    return "json" if head in (b"[", b"{") else "csv"


def decode_text_samples(payload: bytes, fmt: str, *, max_rows: int = MAX_ROWS_DEFAULT,
                        max_cols: int = MAX_COLS_DEFAULT, allow_scalar: bool = False,
                        ) -> tuple[np.ndarray, str | None, int | None]:
    """``fmt`` (``"json"`` or ``"csv"``) samples -> ``(rows, pub, seq)``."""
    if fmt == "json":
        return decode_json_samples(payload, max_rows=max_rows, max_cols=max_cols,
                                   allow_scalar=allow_scalar)
    return decode_csv_samples(payload, max_rows=max_rows, max_cols=max_cols)


def _text(payload: bytes) -> str:
    if payload.startswith(_BOM):
        raise WireError("bad_payload", "payload starts with a UTF-8 byte-order mark; "
                                       "send plain UTF-8")
    try:
        return payload.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WireError("bad_payload", f"not UTF-8 text: {exc}") from None


def sniff(payload: bytes, encoding: str | None = None) -> str:
    """Which decoder a samples payload needs: ``"msgpack"``, ``"json"`` or ``"csv"``.

    A payload whose first byte opens a msgpack map is msgpack whatever its tag
    (the clients' fast path never looks further). Otherwise the zenoh encoding
    decides (``application/json``/``text/json`` -> JSON, ``text/csv`` -> CSV,
    ``application/msgpack`` -> msgpack); an untagged payload (``zenoh/bytes``),
    ``text/plain`` or ``None`` is JSON when its first visible character is ``[``
    or ``{``, and CSV otherwise (a bare number is CSV: one row of one column).

    >>> sniff(b"\\x84\\xa1v\\x01"), sniff(b"[1, 2]"), sniff(b"1,2"), sniff(b"3", "text/json")
    ('msgpack', 'json', 'csv', 'json')
    """
    if payload and payload[0] in MSGPACK_MAP_FIRST_BYTES:
        return "msgpack"
    enc = _base_encoding(encoding)
    if enc in _JSON_ENCODINGS:
        return "json"
    if enc == "text/csv":
        return "csv"
    if enc == "application/msgpack":
        return "msgpack"
    head = payload.lstrip(b" \t\r\n")[:1]
    return "json" if head in (b"[", b"{") else "csv"


def _refuse_constant(name: str) -> float:
    raise WireError("non_finite", f"{name} written as text in a row: not a finite number")


def _number(value: Any, where: str) -> float:
    if type(value) is float:
        if not math.isfinite(value):
            raise WireError("non_finite", f"{where}: {value!r} is beyond float64")
        return value
    if type(value) is int:
        try:
            return float(value)
        except OverflowError:
            raise WireError("non_finite", f"{where}: an integer beyond float64") from None
    raise WireError("bad_shape", f"{where}: {type(value).__name__} {value!r:.40} is not a number")


def _matrix(rows: list[Any], max_rows: int, max_cols: int) -> np.ndarray:
    if len(rows) > max_rows:
        raise WireError("too_many_rows", f"{len(rows)} rows in one message exceeds {max_rows}")
    if not rows:
        raise WireError("empty_batch", "no rows")
    if all(type(v) is not list for v in rows):      # one row of numbers
        rows = [rows]
    width = len(rows[0]) if type(rows[0]) is list else -1
    if width > max_cols:
        raise WireError("bad_shape", f"{width} columns exceeds {max_cols}")
    out = np.empty((len(rows), max(width, 0)), dtype=np.float64)
    for i, row in enumerate(rows):
        if type(row) is not list:
            raise WireError("bad_shape", f"row {i} is a {type(row).__name__}, not a list; "
                                         "rows must be lists of numbers")
        if len(row) != width:
            raise WireError("bad_shape", f"ragged rows: row {i} has {len(row)} values, "
                                         f"row 0 has {width}")
        for j, v in enumerate(row):
            out[i, j] = _number(v, f"row {i}, column {j}")
    if width == 0:
        raise WireError("bad_shape", "rows of zero columns")
    return out


def decode_json_samples(payload: bytes, *, max_rows: int = MAX_ROWS_DEFAULT,
                        max_cols: int = MAX_COLS_DEFAULT, allow_scalar: bool = False,
                        ) -> tuple[np.ndarray, str | None, int | None]:
    """JSON samples -> ``(rows, pub, seq)``; see the module docstring for the forms."""
    text = _text(payload)
    try:
        doc = json.loads(text, parse_constant=_refuse_constant)
    except WireError:
        raise
    except RecursionError:
        raise WireError("bad_payload", "JSON nested too deeply") from None
    except ValueError as exc:
        raise WireError("bad_payload", f"not valid JSON: {exc}") from None
    pub = seq = None
    if type(doc) is dict:
        if doc.get("v", VERSION) != VERSION:
            raise WireError("bad_version", f"unsupported schema version {doc.get('v')!r}")
        pub, seq = check_pub_seq(doc.get("pub"), doc.get("seq"))
        if "rows" not in doc:
            raise WireError("bad_payload", "a JSON samples object needs 'rows'")
        doc = doc["rows"]
        if type(doc) is not list:
            raise WireError("bad_shape", "'rows' must be a list of rows")
    elif type(doc) in (int, float) and allow_scalar:
        doc = [[doc]]
    if type(doc) is not list:
        raise WireError("bad_payload", f"JSON samples must be rows (a list), not "
                                       f"{type(doc).__name__}")
    return _matrix(doc, max_rows, max_cols), pub, seq


def _csv_field_error(lines: list[str]) -> WireError:
    for i, line in enumerate(lines):
        for j, field in enumerate(line.split(",")):
            f = field.strip()
            if f.lower() in _NON_FINITE:
                return WireError("non_finite", f"line {i + 1}, field {j + 1}: {f!r} is not "
                                               "a finite number")
            if not _NUMBER.fullmatch(f):
                what = "a quoted field" if f[:1] in "\"'" else f"{f[:40]!r}"
                return WireError("bad_shape", f"line {i + 1}, field {j + 1}: {what} is not "
                                              "a number")
    return WireError("bad_shape", "not comma-separated numbers")


def decode_csv_samples(payload: bytes, *, max_rows: int = MAX_ROWS_DEFAULT,
                       max_cols: int = MAX_COLS_DEFAULT,
                       ) -> tuple[np.ndarray, None, None]:
    """CSV text lines -> ``(rows, None, None)``; see the module docstring."""
    text = _text(payload)
    if text.endswith("\n"):
        text = text[:-1]
    text = text.replace("\r\n", "\n")
    if not text.strip():
        raise WireError("empty_batch", "no rows")
    n_lines = text.count("\n") + 1
    if n_lines > max_rows:
        raise WireError("too_many_rows", f"{n_lines} rows in one message exceeds {max_rows}")
    first = text.split("\n", 1)[0]
    if first.count(",") + 1 > max_cols:
        raise WireError("bad_shape", f"{first.count(',') + 1} columns exceeds {max_cols}")
    lines = text.split("\n")
    width = first.count(",") + 1
    for i, line in enumerate(lines):
        if not line.strip():
            raise WireError("bad_shape", f"line {i + 1} is empty")
        if line.count(",") + 1 != width:
            raise WireError("bad_shape", f"ragged rows: line {i + 1} has {line.count(',') + 1} "
                                         f"fields, line 1 has {width}")
    if not _CSV_CHARS.fullmatch(payload):
        raise _csv_field_error(lines)
    try:
        values = [float(f) for line in lines for f in line.split(",")]
    except ValueError:
        raise _csv_field_error(lines) from None
    out = np.array(values, dtype=np.float64).reshape(len(lines), width)
    if not np.isfinite(out).all():
        raise WireError("non_finite", "a number beyond float64 (written as text)")
    return out, None, None


def decode_f64_samples(payload: bytes, width: int, *,
                       max_rows: int = MAX_ROWS_DEFAULT) -> np.ndarray:
    """Raw little-endian float64, row-major, ``width`` values a row -> 2-D rows.

    >>> import numpy as np
    >>> decode_f64_samples(np.arange(4.0).tobytes(), 2).tolist()
    [[0.0, 1.0], [2.0, 3.0]]
    """
    if width < 1 or len(payload) % (8 * width):
        raise WireError("bad_shape", f"{len(payload)} bytes are not rows of {width} float64")
    r = len(payload) // (8 * width)
    if r == 0:
        raise WireError("empty_batch", "no rows")
    if r > max_rows:
        raise WireError("too_many_rows", f"{r} rows in one message exceeds {max_rows}")
    return np.frombuffer(payload, dtype="<f8").reshape(r, width)
