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


def decode_samples(payload: bytes, *, max_rows: int = MAX_ROWS_DEFAULT,
                   max_cols: int = 4096) -> tuple[np.ndarray, str | None, int | None]:
    """-> (rows as float64 2-D array, publisher id or None, seq or None).

    Raises :class:`WireError` with codes ``bad_payload``, ``bad_version``,
    ``bad_shape``, ``too_many_rows``.
    """
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as exc:
        raise WireError("bad_payload", f"not valid msgpack: {exc}") from None
    if not isinstance(msg, dict):
        raise WireError("bad_payload", "samples message must be a map")
    if msg.get("v", VERSION) != VERSION:
        raise WireError("bad_version", f"unsupported schema version {msg.get('v')!r}")
    pub = msg.get("pub")
    seq = msg.get("seq")
    if pub is not None and not isinstance(pub, str):
        raise WireError("bad_payload", "pub must be a string")
    if seq is not None and (isinstance(seq, bool) or not isinstance(seq, int) or seq < 0):
        raise WireError("bad_payload", "seq must be a non-negative integer")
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
        arr = np.frombuffer(data, dtype="<f8").reshape(r, c)
    elif "rows" in msg:
        rows = msg["rows"]
        if not isinstance(rows, list):
            raise WireError("bad_shape", "rows must be a list of lists")
        if len(rows) > max_rows:
            raise WireError("too_many_rows", f"{len(rows)} rows in one message exceeds {max_rows}")
        try:
            arr = np.array(rows, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise WireError("bad_shape", f"rows are not a numeric matrix: {exc}") from None
        if arr.ndim != 2:
            raise WireError("bad_shape", "rows must be a list of equal-length lists of numbers")
    else:
        raise WireError("bad_payload", "samples message needs 'data'+'shape' or 'rows'")
    return arr, pub, seq


def check_pub_seq(pub: Any, seq: Any) -> tuple[str | None, int | None]:
    """The optional ``pub`` (a string) and ``seq`` (a non-negative integer) of a samples message."""
    if pub is not None and type(pub) is not str:
        raise WireError("bad_payload", "pub must be a string")
    if seq is not None and (type(seq) is not int or seq < 0):
        raise WireError("bad_payload", "seq must be a non-negative integer")
    return pub, seq
