"""Many samples messages of one publisher decoded at once, without a dict per message.

The clients send samples in one exact layout: a msgpack map of the five keys
``v``, ``pub``, ``seq``, ``shape`` and ``data`` (in any order; ``encode_samples``
puts ``seq`` third, the load generator last), with the raw float64 form.
Consecutive messages of one publisher to one session then differ only in the
bytes of the ``seq`` value and of ``data``. :func:`parse_samples_run` reads
the first message's layout once, checks with a few numpy comparisons over
all of them that every other byte is the same and that the ``seq`` values
follow each other (each message starts where the previous one ended), and
returns the whole run as one :class:`Samples` of ``k * r`` rows that knows
it was ``k`` messages. Per message the cost is a share of one ``bytes.join``
and of those comparisons, instead of an unpack into a dict and a dozen
checks (issue 12, "Cheaper messages").

Anything else (another layout, a second publisher in between, a gap or a
replay in the sequence, a seq whose encoding widens within the run, a bound
exceeded, bad UTF-8 in ``pub``) returns None, and the caller parses those
messages one by one with :func:`parse_samples`, which gives the error codes.
Every run this accepts, :func:`parse_samples` accepts message by message
with the same rows, ``pub`` and ``seq`` values (``tests/wire/test_runs.py``).

>>> import numpy as np
>>> from frisch.wire import encode_samples
>>> msgs = [encode_samples(np.full((2, 3), i), pub="s1", seq=10 + 2 * i) for i in range(4)]
>>> run = parse_samples_run(msgs)
>>> (run.r, run.c, run.pub, run.seq, run.messages, run.step)
(8, 3, 's1', 10, 4, 2)
>>> run.array()[:, 0].tolist()
[0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0]
>>> parse_samples_run(msgs[:1] + msgs[2:]) is None      # a gap: one by one
True
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .codec import VERSION
from .samples import MAX_COLS_DEFAULT, MAX_PUB_LENGTH, MAX_ROWS_DEFAULT, MAX_SEQ, Samples

# msgpack unsigned integer markers -> bytes of the value after the marker
_UINT = {0xcc: 1, 0xcd: 2, 0xce: 4, 0xcf: 8}
_KEYS = frozenset((b"v", b"pub", b"seq", b"shape", b"data"))


def _uint(p: bytes, i: int) -> tuple[int, int, int]:
    """The msgpack unsigned integer at ``p[i]`` -> (value, first value byte, end).

    A positive fixint is its own value byte. Raises IndexError/KeyError when
    ``p[i]`` is not an unsigned integer (the caller treats that as "not the layout").
    """
    h = p[i]
    if h < 0x80:
        return h, i, i + 1
    w = _UINT[h]
    return int.from_bytes(p[i + 1:i + 1 + w], "big"), i + 1, i + 1 + w


def _layout(p: bytes) -> tuple[str, int, int, int, int, int, int, int] | None:
    """The first message's layout -> (pub, seq, r, c, seq_start, seq_end, data_start, data_end).

    None unless ``p`` is exactly the five-key map of the raw form with ``v`` = 1.
    """
    if not p or p[0] != 0x85:
        return None
    i = 1
    seen: set[bytes] = set()
    pub = None
    seq = r = c = vs = ve = ds = de = -1
    for _ in range(5):
        h = p[i]
        if not 0xa0 <= h <= 0xbf:
            return None
        key = p[i + 1:i + 1 + h - 0xa0]
        i += 1 + h - 0xa0
        if key not in _KEYS or key in seen:
            return None
        seen.add(key)
        if key == b"v":
            if p[i] != VERSION:
                return None
            i += 1
        elif key == b"pub":
            h = p[i]
            if 0xa0 <= h <= 0xbf:
                n, i = h - 0xa0, i + 1
            elif h == 0xd9:
                n, i = p[i + 1], i + 2
            elif h == 0xda:
                n, i = int.from_bytes(p[i + 1:i + 3], "big"), i + 3
            else:
                return None
            if n > 4 * MAX_PUB_LENGTH or i + n > len(p):
                return None               # too long in any encoding: parse_samples says why
            pub = p[i:i + n].decode("utf-8")
            if len(pub) > MAX_PUB_LENGTH:
                return None
            i += n
        elif key == b"seq":
            seq, vs, ve = _uint(p, i)
            i = ve
        elif key == b"shape":
            if p[i] != 0x92:
                return None
            r, _, i = _uint(p, i + 1)
            c, _, i = _uint(p, i)
        else:
            h = p[i]
            if h == 0xc4:
                n, ds = p[i + 1], i + 2
            elif h == 0xc5:
                n, ds = int.from_bytes(p[i + 1:i + 3], "big"), i + 3
            elif h == 0xc6:
                n, ds = int.from_bytes(p[i + 1:i + 5], "big"), i + 5
            else:
                return None
            de = i = ds + n
    if i != len(p) or pub is None or de - ds != 8 * r * c:
        return None
    return pub, seq, r, c, vs, ve, ds, de


def parse_samples_run(payloads: Sequence[bytes], max_rows: int = MAX_ROWS_DEFAULT,
                      max_cols: int = MAX_COLS_DEFAULT) -> Samples | None:
    """``k >= 2`` consecutive messages of one publisher as one :class:`Samples`, or None.

    The result has ``r = k * step`` rows (``step`` rows per message, ``messages = k``),
    ``seq`` of the first message, and its rows in a new writable float64 array.
    None means "parse these one by one" (see the module docstring); it is not an error.
    """
    k = len(payloads)
    if k < 2:
        return None
    first = payloads[0]
    size = len(first)
    try:
        found = _layout(first)
    except (IndexError, KeyError, UnicodeDecodeError):
        return None
    if found is None:
        return None
    pub, seq, r, c, vs, ve, ds, de = found
    if not (0 < r <= max_rows and 0 < c <= max_cols) or len(set(map(len, payloads))) != 1:
        return None
    a = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(k, size)
    # every byte outside the seq value and the data is the first message's: compared
    # in the (at most three) stretches around them, not over the whole payloads
    # (np.count_nonzero, not .all()/.any(): a fraction of their call overhead)
    (lo1, hi1), (lo2, hi2) = sorted(((vs, ve), (ds, de)))
    for start, end in ((0, lo1), (hi1, lo2), (hi2, size)):
        if end > start and np.count_nonzero(a[1:, start:end] != a[0, start:end]):
            return None
    w = ve - vs
    if w == 1:
        seqs = a[:, vs].astype(np.int64)
        if first[vs - 1] != 0xcc and np.count_nonzero(seqs >= 0x80):
            return None                   # a fixint run that widened to another marker
    else:                                 # big-endian; uint64 stays unsigned (no wrap to < 0)
        seqs = np.ascontiguousarray(a[:, vs:ve]).view(f">u{w}").ravel()
        if w < 8:
            seqs = seqs.astype(np.int64)
    # each message starts where the previous one ended: seq_i = seq_0 + i * r. In uint64 a
    # difference wraps modulo 2**64, but k * r is far below it, so a wrapped run would
    # end below its start: first <= last, last + r <= MAX_SEQ bound every seq in between.
    last = int(seqs[-1])
    if seq > last or last + r > MAX_SEQ or np.count_nonzero((seqs[1:] - seqs[:-1]) != r):
        return None
    rows = np.ascontiguousarray(a[:, ds:de]).view("<f8").reshape(k * r, c)
    return Samples(rows, None, k * r, c, pub, seq, messages=k)
