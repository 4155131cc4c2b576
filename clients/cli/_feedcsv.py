"""``frisch feed --csv``: a CSV file streamed in chunks of rows, flat memory.

The file is read line by line through the :mod:`csv` module (quoted fields,
``,`` or ``;`` as the delimiter), and the chosen columns are written into one
preallocated float64 block of ``chunk`` rows, handed out when full: memory
stays one block, whatever the file size (1 M x 3 rows: see docs/cli.md).

* a first row with a field that is not a number is a **header**; columns can
  then be picked by name;
* ``columns`` (``--columns a,b,c``) picks columns by header name or by
  0-based index, in that order. Without it, every column whose first data
  value is a number is used, except a timestamp column (a header named
  ``time``, ``timestamp``, ``ts``, ``date`` or ``datetime``): a timestamp is
  fed only when named;
* blank lines and lines starting with ``#`` are skipped; a UTF-8 BOM is
  ignored;
* a later field that is not a number stops with ``FILE:LINE: column C: ...``.
"""

from __future__ import annotations

import csv
import io  # noqa: F401 (the doctests)
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import BinaryIO

import numpy as np

TIMESTAMP_NAMES = frozenset({"time", "timestamp", "ts", "date", "datetime", "t"})


class CsvError(ValueError):
    """A CSV file that cannot be fed: ``FILE:LINE: what``."""


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


class CsvSource:
    """Rows of a CSV file as float64 chunks; ``bytes_read`` follows the progress.

    >>> src = CsvSource(io.BytesIO(b'time,a,"b"\\n2024-01-01,1,2\\n2024-01-02,3,"4"\\n'),
    ...                 name="x.csv", chunk=10)
    >>> [c.tolist() for c in src], src.names, src.rows
    ([[[1.0, 2.0], [3.0, 4.0]]], ['a', 'b'], 2)
    >>> src = CsvSource(io.BytesIO(b'time,a,b\\n5,1,2\\n'), columns="b,time", chunk=10)
    >>> [c.tolist() for c in src], src.names
    ([[[2.0, 5.0]]], ['b', 'time'])
    """

    def __init__(self, fh: BinaryIO, *, name: str = "<csv>", columns: str | None = None,
                 chunk: int = 10_000) -> None:
        self.fh = fh
        self.name = name
        self.wanted = [c.strip() for c in columns.split(",")] if columns else None
        if self.wanted is not None and not all(self.wanted):
            raise CsvError(f"--columns: empty column name in {columns!r}")
        self.chunk = max(1, int(chunk))
        self.bytes_read = 0
        self.rows = 0
        self.names: list[str] = []
        self.indices: list[int] = []

    # ------------------------------------------------------------------ lines
    def _lines(self) -> Iterator[str]:
        """Decoded lines (BOM dropped), counting bytes; comments and blanks become ''."""
        first = True
        for raw in self.fh:
            self.bytes_read += len(raw)
            line = raw.decode("utf-8-sig" if first else "utf-8", errors="replace")
            first = False
            stripped = line.strip()
            if not stripped or stripped.startswith("#"):
                yield ""           # keeps csv's line numbers aligned with the file's
                continue
            yield line

    # ---------------------------------------------------------------- columns
    def _choose(self, header: list[str] | None, first: list[str], lineno: int) -> None:
        width = len(first)
        names = header if header is not None else [str(i) for i in range(width)]
        if self.wanted is None:
            chosen = [i for i in range(width)
                      if _number(first[i]) is not None
                      and not (header is not None and names[i].strip().lower()
                               in TIMESTAMP_NAMES)]
            if not chosen:
                raise CsvError(f"{self.name}:{lineno}: no numeric column "
                               f"(use --columns to pick columns)")
        else:
            chosen = []
            by_name = {n.strip(): i for i, n in enumerate(names)} if header is not None else {}
            for want in self.wanted:
                if want in by_name:
                    chosen.append(by_name[want])
                elif want.isdigit() and int(want) < width:
                    chosen.append(int(want))
                else:
                    have = ", ".join(n.strip() for n in names) if header is not None \
                        else f"indices 0..{width - 1}"
                    raise CsvError(f"{self.name}: --columns: no column {want!r} ({have})")
        self.indices = chosen
        self.names = [names[i].strip() for i in chosen]

    # ------------------------------------------------------------------ chunks
    def __iter__(self) -> Iterator[np.ndarray]:
        lines = self._lines()
        sample: list[str] = []
        for line in lines:                 # the delimiter from the first content line
            sample.append(line)
            if line:
                break
        if not any(sample):
            raise CsvError(f"{self.name}: no rows")
        delimiter = ";" if sample[-1].count(";") > sample[-1].count(",") else ","
        reader = csv.reader(_chain(sample, lines), delimiter=delimiter, skipinitialspace=True)
        header: list[str] | None = None
        block: np.ndarray | None = None
        fill = 0
        width = 0
        for row in reader:
            if not row or (len(row) == 1 and not row[0].strip()):
                continue
            lineno = reader.line_num
            if block is None:
                # a first row without a single number is a header
                if header is None and all(_number(f) is None for f in row):
                    header = row
                    continue
                self._choose(header, row, lineno)
                width = len(header) if header is not None else len(row)
                block = np.empty((self.chunk, len(self.indices)), dtype=np.float64)
            if len(row) != width:
                raise CsvError(f"{self.name}:{lineno}: {len(row)} fields, expected {width}")
            out = block[fill]
            for j, i in enumerate(self.indices):
                try:
                    out[j] = float(row[i])
                except ValueError:
                    raise CsvError(f"{self.name}:{lineno}: column {self.names[j]!r}: not a "
                                   f"number: {row[i]!r}") from None
            fill += 1
            self.rows += 1
            if fill == self.chunk:
                yield block.copy()
                fill = 0
        if block is None:
            raise CsvError(f"{self.name}: no rows")
        if fill:
            yield block[:fill].copy()


def _chain(first: Iterable[str], rest: Iterable[str]) -> Iterator[str]:
    yield from first
    yield from rest


def open_csv(path: str) -> tuple[BinaryIO, int | None]:
    """The file (``-``: stdin) in binary, and its size when known (the progress total)."""
    if path == "-":
        return sys.stdin.buffer, None
    fh = open(path, "rb")  # noqa: SIM115 (closed by the caller)
    try:
        size = os.fstat(fh.fileno()).st_size
    except OSError:
        size = None
    return fh, size


def progress_bar(enabled: bool, total: int | None, desc: str, *, mininterval: float = 0.2
                 ) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    """``(update(bytes_read, rows), close)``: a tqdm bar on stderr, or nothing."""
    if not enabled:
        return (lambda _b, _r: None), (lambda: None)
    from tqdm import tqdm

    bar = tqdm(total=total, unit="B", unit_scale=True, unit_divisor=1024, desc=desc,
               file=sys.stderr, leave=False, dynamic_ncols=True, mininterval=mininterval)
    last = [0]

    def update(bytes_read: int, rows: int) -> None:
        bar.set_postfix_str(f"{rows} rows", refresh=False)
        bar.update(bytes_read - last[0])
        last[0] = bytes_read

    return update, bar.close


def show_progress(no_progress: bool) -> bool:
    """A bar only on a terminal: stdout and stderr both TTYs, and no ``--no-progress``."""
    return not no_progress and sys.stderr.isatty() and sys.stdout.isatty()
