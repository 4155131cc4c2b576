"""``frisch feed --csv``: streamed in chunks (flat memory), header and columns by name,
quoted fields, timestamps, progress bar only on a terminal."""

from __future__ import annotations

import io
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest

from frisch.clients.cli import _feedcsv
from frisch.clients.cli._feedcsv import CsvError, CsvSource
from tests.e2e_support import ROOT


def read(text: str | bytes, **kw) -> tuple[np.ndarray, CsvSource]:
    data = text.encode() if isinstance(text, str) else text
    src = CsvSource(io.BytesIO(data), name="t.csv", **kw)
    chunks = list(src)
    return np.concatenate(chunks), src


def test_header_quoted_fields_and_a_timestamp_column() -> None:
    text = ('"time","flow, m3/h",level,label\n'
            '2026-01-01T00:00:00Z,"1.5",2,pump-1\n'
            '2026-01-01T00:00:01Z,"2.5",3,"pump, 2"\n')
    arr, src = read(text)
    assert arr.tolist() == [[1.5, 2.0], [2.5, 3.0]]
    assert src.names == ["flow, m3/h", "level"]        # time and the label left out


def test_columns_by_name_or_index_in_the_given_order() -> None:
    text = "ts,a,b,c\n10,1,2,3\n11,4,5,6\n"
    assert read(text)[0].tolist() == [[1, 2, 3], [4, 5, 6]]        # ts skipped by default
    assert read(text, columns="c,a")[0].tolist() == [[3, 1], [6, 4]]
    assert read(text, columns="ts,b")[0].tolist() == [[10, 2], [11, 5]]   # named: kept
    assert read(text, columns="3,1")[0].tolist() == [[3, 1], [6, 4]]      # 0-based indices
    assert read("1,2,3\n4,5,6\n", columns="2,0")[0].tolist() == [[3, 1], [6, 4]]
    with pytest.raises(CsvError, match="no column 'd'"):
        read(text, columns="a,d")


def test_semicolons_bom_comments_blank_lines_and_no_header() -> None:
    arr, src = read(b"\xef\xbb\xbf# comment\n\n1;2\n  \n# more\n3;4\n")
    assert arr.tolist() == [[1, 2], [3, 4]] and src.rows == 2


def test_errors_name_the_line_and_the_column() -> None:
    with pytest.raises(CsvError, match=r"t.csv:3: column 'b': not a number: 'x'"):
        read("a,b\n1,2\n3,x\n")
    with pytest.raises(CsvError, match=r"t.csv:3: 3 fields, expected 2"):
        read("a,b\n1,2\n3,4,5\n")
    with pytest.raises(CsvError, match="no rows"):
        read("a,b\n")
    with pytest.raises(CsvError, match="no rows"):
        read("# nothing\n\n")
    with pytest.raises(CsvError, match="no numeric column"):
        read("name,when\nx,y\n")


def test_chunks_are_bounded_and_exact() -> None:
    rows = np.arange(2500 * 3, dtype=float).reshape(2500, 3) / 7
    text = "\n".join(",".join(repr(v) for v in r) for r in rows.tolist()) + "\n"
    src = CsvSource(io.BytesIO(text.encode()), chunk=1000)
    chunks = list(src)
    assert [c.shape for c in chunks] == [(1000, 3), (1000, 3), (500, 3)]
    assert np.array_equal(np.concatenate(chunks), rows)            # float text round-trips
    assert src.bytes_read == len(text.encode())


def test_memory_stays_flat_whatever_the_file_size(tmp_path) -> None:
    """Peak Python heap while streaming 20k and 200k rows: the same (one chunk), not
    proportional to the file (the old reader held every row as Python lists)."""
    peaks = []
    for n in (20_000, 200_000):
        path = tmp_path / f"{n}.csv"
        rng = np.random.default_rng(n)
        with open(path, "w") as fh:
            fh.write("time,a,b,c\n")
            np.savetxt(fh, np.column_stack([np.arange(n), rng.standard_normal((n, 3))]),
                       delimiter=",", fmt="%.17g")
        fh, _ = _feedcsv.open_csv(str(path))
        tracemalloc.start()
        try:
            total = 0
            for chunk in CsvSource(fh, name=str(path), chunk=1000):
                total += chunk.shape[0]
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
            fh.close()
        assert total == n
    assert peaks[1] < 1.5 * peaks[0] + 100_000, peaks
    assert peaks[1] < 2_000_000, peaks


def test_progress_only_on_a_terminal(monkeypatch) -> None:
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stdout", Tty())
    monkeypatch.setattr(sys, "stderr", Tty())
    assert _feedcsv.show_progress(no_progress=False)
    assert not _feedcsv.show_progress(no_progress=True)
    monkeypatch.setattr(sys, "stdout", io.StringIO())        # piped stdout: no bar
    assert not _feedcsv.show_progress(no_progress=False)
    monkeypatch.setattr(sys, "stdout", Tty())
    monkeypatch.setattr(sys, "stderr", io.StringIO())        # redirected stderr: no bar
    assert not _feedcsv.show_progress(no_progress=False)
    # the bar itself: tqdm on stderr
    err = Tty()
    monkeypatch.setattr(sys, "stderr", err)
    update, close = _feedcsv.progress_bar(True, 1000, "feed x", mininterval=0)
    update(500, 10)
    update(1000, 20)
    close()
    assert "feed x" in err.getvalue() and "20 rows" in err.getvalue()


def test_feed_csv_through_a_daemon(daemon, tmp_path) -> None:
    proc, client = daemon
    client.create("csv/a", "frisch", n=2)
    path = tmp_path / "sensor.csv"
    lines = ["timestamp,site,u,y"] + [f'2026-01-01T00:00:{i % 60:02d},"A, north",{i / 10},'
                                      f'{2 * i / 10 + 1}' for i in range(3001)]
    path.write_text("\n".join(lines) + "\n")
    cmd = [sys.executable, "-m", "frisch.clients.cli", "feed", "csv/a", "--connect",
           proc.endpoint, "--csv", str(path), "--columns", "u,y", "--batch", "500"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "fed 3001 rows x 2 columns" in out.stdout
    assert "rows/s" not in out.stderr and "\r" not in out.stderr      # no bar when piped
    assert client.stats("csv/a")["csv/a"]["stream"]["samples"] == 3001
    bad = tmp_path / "bad.csv"
    bad.write_text("u,y\n1,2\n3,oops\n")
    cmd[cmd.index(str(path))] = str(bad)
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "bad.csv:3: column 'y': not a number" in out.stderr
