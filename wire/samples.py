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
MAX_SEQ = 2**53          # seq + rows of a samples message never exceeds it (bad_seq)
MAX_PUB_LENGTH = 256     # characters of a publisher id
_NUMBER_TYPES = frozenset((int, float))


class Samples:
    """One checked samples message: ``r`` rows of ``c`` columns from ``pub`` at ``seq``.

    Exactly one of ``raw`` (the little-endian float64 bytes of the raw form)
    and ``rows`` (a float64 array, from the ``rows`` form) is set. A run of
    ``messages`` consecutive messages of ``step = r / messages`` rows each
    (:func:`frisch.wire.parse_samples_run`) is one Samples; :meth:`pieces`
    splits it back into its messages.
    """

    __slots__ = ("rows", "raw", "r", "c", "pub", "seq", "messages", "step")

    def __init__(self, rows: np.ndarray | None, raw: bytes | None, r: int, c: int,
                 pub: str | None, seq: int | None, messages: int = 1) -> None:
        self.rows, self.raw, self.r, self.c, self.pub, self.seq = rows, raw, r, c, pub, seq
        self.messages = messages
        self.step = r // messages if messages > 1 else r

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
        out = Samples(self.rows[skip:], None, self.r - skip, self.c, self.pub, self.seq)
        if self.messages > 1:
            out.messages, out.step = self.messages, self.step
        return out

    def pieces(self) -> list[Samples]:
        """A run's messages, one Samples each; a single message is ``[self]``.

        After :meth:`tail` the first piece is what is left of its message.
        """
        if self.messages == 1:
            return [self]
        step, c = self.step, self.c
        rows = self.array()
        seq = None if self.seq is None else self.seq + self.messages * step - self.r
        out: list[Samples] = []
        at, n = 0, self.r % step or step
        while at < self.r:
            out.append(Samples(rows[at:at + n], None, n, c, self.pub,
                               None if seq is None else seq + at))
            at, n = at + n, step
        return out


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
    if type(seq) is not int or seq < 0:          # bool is not int here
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


def check_pub_seq(pub: Any, seq: Any, rows: int = 0) -> tuple[str | None, int | None]:
    """:func:`check_pub` and :func:`check_seq` together."""
    return check_pub(pub), check_seq(seq, rows)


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


def parse_samples(payload: bytes, max_rows: int = MAX_ROWS_DEFAULT,
                  max_cols: int = MAX_COLS_DEFAULT) -> Samples:
    """Check one samples message against the schema -> :class:`Samples`.

    Raises :class:`WireError` with codes ``bad_payload``, ``bad_version``,
    ``bad_shape``, ``too_many_rows``. The raw form is never handed to numpy
    here; the ``rows`` form is converted to a float64 array.
    """
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=False,
                              max_array_len=max(max_rows, max_cols, 16))
    except ValueError as exc:
        if "max_array_len" in str(exc):
            raise WireError("bad_shape", f"an array longer than max(rows={max_rows}, "
                                         f"cols={max_cols}): {exc}") from None
        raise WireError("bad_payload", f"not valid msgpack: {exc}") from None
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
                and type(pub) is str and len(pub) <= MAX_PUB_LENGTH
                and type(seq) is int and seq >= 0 and msg.get("v") == 1):
            r, c = shape
            if (type(r) is int and type(c) is int and 0 <= r <= max_rows and 0 <= c <= max_cols
                    and len(data) == 8 * r * c and seq + r <= MAX_SEQ):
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
        check_seq(seq, r)
        return Samples(None, data, r, c, pub, seq)
    if "rows" in msg:
        rows = msg["rows"]
        r, c = check_rows(rows, max_rows, max_cols)
        check_seq(seq, r)
        try:
            arr = np.array(rows, dtype=np.float64).reshape(r, c)
        except (TypeError, ValueError, OverflowError) as exc:
            raise WireError("bad_shape", f"rows are not a numeric matrix: {exc}") from None
        return Samples(arr, None, r, c, pub, seq)
    raise WireError("bad_payload", "samples message needs 'data'+'shape' or 'rows'")


def decode_samples(payload: bytes, *, max_rows: int = MAX_ROWS_DEFAULT,
                   max_cols: int = MAX_COLS_DEFAULT
                   ) -> tuple[np.ndarray, str | None, int | None]:
    """-> (rows as float64 2-D array, publisher id or None, seq or None).

    The rules of :func:`parse_samples` (same error codes and messages).
    """
    msg = parse_samples(payload, max_rows, max_cols)
    return msg.array(), msg.pub, msg.seq
