"""The samples schema (put on ``<prefix>/<name>/@samples``), in one place.

A samples message is a msgpack map::

    {"v": 1, "pub": "<publisher id>", "seq": <index of the first row in that
     publisher's stream>, "shape": [rows, cols], "data": <raw little-endian
     float64 bytes>}
    # or, for hand-written publishers:
    {"v": 1, "pub": ..., "seq": ..., "rows": [[...], ...]}

``seq`` counts rows, not messages: a message of r rows starting at seq s is
followed by one starting at s + r, so a gap is a number of missing samples.
``pub`` and ``seq`` are optional (a publisher without them is not tracked).

:func:`parse_samples` is the one implementation of these rules. The daemon's
ingest worker calls it for every message: the raw form stays ``bytes`` (no
numpy call per message) until a group of messages is joined into one update.
:func:`decode_samples` is the same check returning a numpy array.

>>> import numpy as np
>>> msg = parse_samples(encode_samples(np.ones((2, 3)), pub="s1", seq=10))
>>> (msg.r, msg.c, msg.pub, msg.seq, msg.raw is not None)
(2, 3, 's1', 10, True)
>>> msg.tail(1).array().tolist()
[[1.0, 1.0, 1.0]]
>>> decode_samples(encode_samples([[1, 2]], raw=False))[0].tolist()
[[1.0, 2.0]]
>>> try:
...     parse_samples(encode_samples(np.ones((5, 2))), max_rows=4)
... except WireError as exc:
...     print(exc.code)
too_many_rows
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

from .codec import VERSION, WireError

MAX_ROWS_DEFAULT = 100_000
MAX_COLS_DEFAULT = 4096


class Samples:
    """One checked samples message: ``r`` rows of ``c`` columns from ``pub`` at ``seq``.

    Exactly one of ``raw`` (the little-endian float64 bytes of the raw form)
    and ``rows`` (a float64 array, from the ``rows`` form) is set.
    """

    __slots__ = ("rows", "raw", "r", "c", "pub", "seq")

    def __init__(self, rows: np.ndarray | None, raw: bytes | None, r: int, c: int,
                 pub: str | None, seq: int | None) -> None:
        self.rows, self.raw, self.r, self.c, self.pub, self.seq = rows, raw, r, c, pub, seq

    def array(self) -> np.ndarray:
        """The rows as an ``r x c`` float64 array (read-only for the raw form)."""
        if self.rows is not None:
            return self.rows
        return np.frombuffer(self.raw, dtype="<f8").reshape(self.r, self.c)  # type: ignore[arg-type]

    def tail(self, skip: int) -> Samples:
        """The same message without its first ``skip`` rows (``seq`` is kept)."""
        if self.raw is not None:
            return Samples(None, self.raw[8 * skip * self.c:], self.r - skip, self.c,
                           self.pub, self.seq)
        assert self.rows is not None
        return Samples(self.rows[skip:], None, self.r - skip, self.c, self.pub, self.seq)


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


def check_pub_seq(pub: Any, seq: Any) -> tuple[str | None, int | None]:
    """The optional ``pub`` (a string) and ``seq`` (a non-negative integer) of a message."""
    if pub is not None and type(pub) is not str:
        raise WireError("bad_payload", "pub must be a string")
    if seq is not None and (type(seq) is not int or seq < 0):     # bool is not int here
        raise WireError("bad_payload", "seq must be a non-negative integer")
    return pub, seq


def parse_samples(payload: bytes, max_rows: int = MAX_ROWS_DEFAULT,
                  max_cols: int = MAX_COLS_DEFAULT) -> Samples:
    """Check one samples message against the schema -> :class:`Samples`.

    Raises :class:`WireError` with codes ``bad_payload``, ``bad_version``,
    ``bad_shape``, ``too_many_rows``. The raw form is never handed to numpy
    here; the ``rows`` form is converted to a float64 array.
    """
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises a zoo of types
        raise WireError("bad_payload", f"not valid msgpack: {exc}") from None
    # fast path: the raw form as the clients send it, every field well-formed (the
    # checks below would accept it too; this only skips them for the common case)
    if type(msg) is dict and len(msg) == 5:
        data = msg.get("data")
        shape = msg.get("shape")
        pub = msg.get("pub")
        seq = msg.get("seq")
        if (type(data) is bytes and type(shape) is list and len(shape) == 2
                and type(pub) is str and type(seq) is int and seq >= 0 and msg.get("v") == 1):
            r, c = shape
            if (type(r) is int and type(c) is int and 0 <= r <= max_rows and 0 <= c <= max_cols
                    and len(data) == 8 * r * c):
                return Samples(None, data, r, c, pub, seq)
    if type(msg) is not dict:
        raise WireError("bad_payload", "samples message must be a map")
    if msg.get("v", VERSION) != VERSION:
        raise WireError("bad_version", f"unsupported schema version {msg.get('v')!r}")
    pub, seq = check_pub_seq(msg.get("pub"), msg.get("seq"))
    if "data" in msg:
        shape, data = msg.get("shape"), msg["data"]
        if (type(shape) is not list or len(shape) != 2 or type(shape[0]) is not int
                or type(shape[1]) is not int or shape[0] < 0 or shape[1] < 0):
            raise WireError("bad_shape", "shape must be [rows, cols] of non-negative integers")
        if type(data) is not bytes:
            raise WireError("bad_payload", "data must be bytes")
        r, c = shape
        if r > max_rows:
            raise WireError("too_many_rows", f"{r} rows in one message exceeds {max_rows}")
        if c > max_cols:
            raise WireError("bad_shape", f"{c} columns exceeds {max_cols}")
        if len(data) != 8 * r * c:
            raise WireError("bad_shape", f"{len(data)} bytes do not hold a {r}x{c} float64 array")
        return Samples(None, data, r, c, pub, seq)
    if "rows" in msg:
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
        return Samples(arr, None, arr.shape[0], arr.shape[1], pub, seq)
    raise WireError("bad_payload", "samples message needs 'data'+'shape' or 'rows'")


def decode_samples(payload: bytes, *, max_rows: int = MAX_ROWS_DEFAULT,
                   max_cols: int = MAX_COLS_DEFAULT
                   ) -> tuple[np.ndarray, str | None, int | None]:
    """-> (rows as float64 2-D array, publisher id or None, seq or None).

    The rules of :func:`parse_samples` (same error codes and messages).
    """
    msg = parse_samples(payload, max_rows, max_cols)
    return msg.array(), msg.pub, msg.seq
