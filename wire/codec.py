"""Payloads: msgpack maps with a schema version ``v``.

Samples have their own module (:mod:`frisch.wire.samples`).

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


def encode_map(items: list[tuple[Any, bytes]]) -> bytes:
    """A msgpack map from keys and values that are already encoded (spliced, not re-encoded).

    >>> decode(encode_map([("a", encode([1, 2])), ("b", encode({"c": 3}))]))
    {'a': [1, 2], 'b': {'c': 3}}
    """
    return b"".join([map_header(len(items)), *[map_entry(key, value) for key, value in items]])


def map_header(n: int) -> bytes:
    """The header of a msgpack map of ``n`` pairs; its pairs (:func:`map_entry`) follow it.

    >>> decode(map_header(2) + map_entry("a", encode(1)) + map_entry(2, encode("b")))
    {'a': 1, 2: 'b'}
    """
    return _HEADERS.pack_map_header(n)


def map_entry(key: Any, value: bytes) -> bytes:
    """One pair of a msgpack map, its ``value`` already encoded (after :func:`map_header`)."""
    # str keys: the bytes encode() gives, without a Packer each
    return (_HEADERS.pack(key) if type(key) is str else encode(key)) + value


_HEADERS = msgpack.Packer(use_bin_type=True)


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
