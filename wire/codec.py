"""Payloads: msgpack maps with a schema version ``v``.

Samples (put on ``@samples``)::

    {"v": 1, "pub": "<publisher id>", "seq": <index of the first row in that
     publisher's stream>, "shape": [rows, cols], "data": <raw little-endian
     float64 bytes>}
    # or, for hand-written publishers:
    {"v": 1, "pub": ..., "seq": ..., "rows": [[...], ...]}

``seq`` counts rows, not messages: a message of r rows starting at seq s is
followed by one starting at s + r, so a gap is a number of missing samples.
``pub`` and ``seq`` are optional (a publisher without them is not tracked).

Bounds, checked before any row is decoded:

* ``seq + rows <= MAX_SEQ = 2**53`` (code ``bad_seq``). 2**53 is exact in a
  float64 (JSON and JavaScript readers keep it), a publisher at 10 million
  rows a second needs 28 years to reach it, and a position or a sum of a
  few thousand of them stays far below msgpack's 2**64 - 1, so no counter
  the daemon derives from ``seq`` makes a reply or a snapshot unencodable.
  (A counter that *accumulates* gaps, such as ``missing``, must still
  saturate on its own: 2048 fresh publishers each starting at 2**53 - 1
  would add up to 2**64.)
* ``pub`` is a string of at most ``MAX_PUB_LENGTH`` characters (``bad_payload``):
  the daemon keeps it per session and repeats it in every ``@stats`` reply.
* the ``rows`` form is checked for its shape while it is unpacked (no array
  longer than ``max(max_rows, max_cols)`` is ever built; then at most
  ``max_rows`` rows of at most ``max_cols`` equal-length columns), code
  ``too_many_rows`` or ``bad_shape``, and every value must be an integer or a
  float: strings, booleans, nulls and maps are ``bad_shape`` (never converted
  to numbers).

Errors (``reply_err``)::

    {"v": 1, "code": "<machine-readable>", "message": "<human>"}

Every other payload is a plain map. numpy arrays inside a map (estimator
state in snapshots) are an msgpack extension: dtype, shape and raw bytes, so
round trips are exact.
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

VERSION = 1
_ND_EXT = 42
MAX_ROWS_DEFAULT = 100_000
MAX_SEQ = 2**53          # seq + rows of a samples message never exceeds it (bad_seq)
MAX_PUB_LENGTH = 256     # characters of a publisher id
_NUMBER_TYPES = frozenset((int, float))


class WireError(ValueError):
    """A payload that does not follow the schema. ``code`` goes on the wire."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        if arr.dtype.kind not in "biuf":
            raise TypeError(f"cannot encode array of dtype {arr.dtype}")
        header = msgpack.packb([arr.dtype.str, list(arr.shape)])
        return msgpack.ExtType(_ND_EXT, header + arr.tobytes())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _ext_hook(code: int, data: bytes) -> Any:
    if code != _ND_EXT:
        return msgpack.ExtType(code, data)
    unpacker = msgpack.Unpacker(raw=False)
    unpacker.feed(data)
    dtype, shape = unpacker.unpack()
    offset = unpacker.tell()
    return np.frombuffer(data[offset:], dtype=np.dtype(dtype)).reshape(shape).copy()


def encode(obj: Any) -> bytes:
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def decode(payload: bytes | bytearray | memoryview, *, max_size: int | None = None) -> Any:
    if max_size is not None and len(payload) > max_size:
        raise WireError("too_large", f"payload of {len(payload)} bytes exceeds {max_size}")
    try:
        return msgpack.unpackb(bytes(payload), raw=False, ext_hook=_ext_hook,
                               strict_map_key=False)
    except Exception as exc:  # msgpack raises a zoo of types
        raise WireError("bad_payload", f"not valid msgpack: {exc}") from None


def encode_error(code: str, message: str) -> bytes:
    return encode({"v": VERSION, "code": code, "message": message})


def decode_error(payload: bytes) -> tuple[str, str]:
    try:
        obj = decode(payload)
        return str(obj.get("code", "error")), str(obj.get("message", ""))
    except (WireError, AttributeError):
        return "error", bytes(payload).decode("utf-8", "replace")


def encode_samples(rows: Any, *, pub: str | None = None, seq: int | None = None,
                   raw: bool = True) -> bytes:
    """A samples message. ``raw`` sends little-endian float64 bytes (fast)."""
    arr = np.asarray(rows, dtype="<f8")
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    msg: dict[str, Any] = {"v": VERSION}
    if pub is not None:
        msg["pub"] = pub
        msg["seq"] = int(seq or 0)
    if raw:
        msg["shape"] = list(arr.shape)
        msg["data"] = np.ascontiguousarray(arr).tobytes()
    else:
        msg["rows"] = arr.tolist()
    return msgpack.packb(msg, use_bin_type=True)


def check_seq(seq: Any, rows: int = 0) -> int | None:
    """A samples message's ``seq`` (None when absent), for a message of ``rows`` rows.

    Raises :class:`WireError` ``bad_payload`` (not a non-negative integer) or
    ``bad_seq`` (``seq + rows`` past :data:`MAX_SEQ`).
    """
    if seq is None:
        return None
    if type(seq) is not int or seq < 0:
        raise WireError("bad_payload", "seq must be a non-negative integer")
    if seq + rows > MAX_SEQ:
        raise WireError("bad_seq", f"seq {seq} + {rows} rows exceeds MAX_SEQ = 2**53 "
                                   f"({MAX_SEQ})")
    return seq


def check_pub(pub: Any) -> str | None:
    """A samples message's ``pub`` (None when absent): a string of <= MAX_PUB_LENGTH."""
    if pub is None:
        return None
    if type(pub) is not str:
        raise WireError("bad_payload", "pub must be a string")
    if len(pub) > MAX_PUB_LENGTH:
        raise WireError("bad_payload", f"pub of {len(pub)} characters exceeds "
                                       f"MAX_PUB_LENGTH = {MAX_PUB_LENGTH}")
    return pub


def check_rows(rows: Any, max_rows: int, max_cols: int) -> tuple[int, int]:
    """Shape and value types of the ``rows`` form, before numpy sees it -> (rows, cols)."""
    if type(rows) is not list:
        raise WireError("bad_shape", "rows must be a list of lists")
    if len(rows) > max_rows:
        raise WireError("too_many_rows", f"{len(rows)} rows in one message exceeds {max_rows}")
    if not rows:
        return 0, 0
    first = rows[0]
    if type(first) is not list:
        raise WireError("bad_shape", "rows must be a list of equal-length lists of numbers")
    cols = len(first)
    if cols > max_cols:
        raise WireError("bad_shape", f"{cols} columns exceeds {max_cols}")
    for row in rows:
        if type(row) is not list or len(row) != cols:
            raise WireError("bad_shape", "rows must be a list of equal-length lists of numbers")
        if not _NUMBER_TYPES.issuperset(map(type, row)):
            bad = next(x for x in row if type(x) not in _NUMBER_TYPES)
            raise WireError("bad_shape", f"rows must hold numbers only, got {_kind(bad)}")
    return len(rows), cols


def _kind(value: Any) -> str:
    return "a boolean" if isinstance(value, bool) else f"a {type(value).__name__} {value!r:.40}"


def decode_samples(payload: bytes, *, max_rows: int = MAX_ROWS_DEFAULT,
                   max_cols: int = 4096) -> tuple[np.ndarray, str | None, int | None]:
    """-> (rows as float64 2-D array, publisher id or None, seq or None).

    Raises :class:`WireError` with codes ``bad_payload``, ``bad_version``,
    ``bad_shape``, ``too_many_rows``, ``bad_seq``. Every bound is checked
    before a row is decoded (see the module docstring): msgpack refuses, while
    unpacking, any array longer than ``max(max_rows, max_cols)``, so a
    1 x 5 000 000 ``rows`` message costs no more than its bytes.
    """
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=False,
                              max_array_len=max(max_rows, max_cols, 16))
    except ValueError as exc:
        if "max_array_len" in str(exc):
            raise WireError("bad_shape", f"an array longer than max(rows={max_rows}, "
                                         f"cols={max_cols}): {exc}") from None
        raise WireError("bad_payload", f"not valid msgpack: {exc}") from None
    except Exception as exc:
        raise WireError("bad_payload", f"not valid msgpack: {exc}") from None
    if not isinstance(msg, dict):
        raise WireError("bad_payload", "samples message must be a map")
    if msg.get("v", VERSION) != VERSION:
        raise WireError("bad_version", f"unsupported schema version {msg.get('v')!r}")
    pub = check_pub(msg.get("pub"))
    seq = check_seq(msg.get("seq"))
    if "data" in msg:
        shape, data = msg.get("shape"), msg["data"]
        if (not isinstance(shape, list) or len(shape) != 2
                or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                           for s in shape)):
            raise WireError("bad_shape", "shape must be [rows, cols] of non-negative integers")
        if not isinstance(data, (bytes, bytearray)):
            raise WireError("bad_payload", "data must be bytes")
        r, c = shape
        if r > max_rows:
            raise WireError("too_many_rows", f"{r} rows in one message exceeds {max_rows}")
        if c > max_cols:
            raise WireError("bad_shape", f"{c} columns exceeds {max_cols}")
        if len(data) != 8 * r * c:
            raise WireError("bad_shape", f"{len(data)} bytes do not hold a {r}x{c} float64 array")
        check_seq(seq, r)
        arr = np.frombuffer(data, dtype="<f8").reshape(r, c)
    elif "rows" in msg:
        rows = msg["rows"]
        r, c = check_rows(rows, max_rows, max_cols)
        check_seq(seq, r)
        try:
            arr = np.array(rows, dtype=np.float64).reshape(r, c)
        except (TypeError, ValueError, OverflowError) as exc:
            raise WireError("bad_shape", f"rows are not a numeric matrix: {exc}") from None
    else:
        raise WireError("bad_payload", "samples message needs 'data'+'shape' or 'rows'")
    return arr, pub, seq
