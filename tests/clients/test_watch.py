"""``frisch watch``: frames rendered from a recorded set of estimate publications.

The recording is a list of publication bodies as the daemon puts them on
``<prefix>/<name>/@estimate`` (``{"v", "name", "kind", "daemon", "time",
"estimate"}``, the estimate carrying its ``stream`` counters), built from
in-process estimators plus hand-made edge cases (an empty solution box, an
unidentifiable session, stream errors, a session not ready yet).
tests/clients/test_watch_e2e.py records real publications from a daemon.
"""

from __future__ import annotations

import argparse
import io
import threading
from typing import Any

import numpy as np
import pytest

from frisch import estimators
from frisch.clients.view import BLOCKS, WatchState, pick, render_frame, run_watch, sparkline

T0 = 1_700_000_000.0


def stream(samples: int, errors: int = 0, codes: dict[str, int] | None = None,
           last_update: float = T0) -> dict[str, Any]:
    return {"messages": samples // 10, "samples": samples, "missing": 0, "duplicates": 0,
            "rejected": 0, "errors": errors, "resets": 0, "publishers": {},
            "error_codes": codes or {}, "version": samples, "last_update": last_update}


def publication(name: str, kind: str, t: float, est: dict[str, Any], **stream_kw: Any
                ) -> dict[str, Any]:
    est = {**est, "stream": stream(int(est.get("samples", 0)), last_update=t, **stream_kw)}
    return {"v": 1, "name": name, "kind": kind, "daemon": "d1", "time": t, "estimate": est}


def recorded(kind: str, name: str, n_pubs: int = 10, rows_per_pub: int = 100,
             dt: float = 1.0, **stream_kw: Any) -> list[dict[str, Any]]:
    """Publications of a session fed ``rows_per_pub`` rows every ``dt`` seconds."""
    cls = estimators.get(kind)
    cfg = cls.example_config()
    est = estimators.create(kind, **cfg)
    rows = cls.simulate(cfg, n_pubs * rows_per_pub, np.random.default_rng(7))
    out = []
    for i in range(n_pubs):
        est.update(rows[i * rows_per_pub:(i + 1) * rows_per_pub])
        out.append(publication(name, kind, T0 + i * dt, est.estimate(), **stream_kw))
    return out


def edge_cases() -> list[dict[str, Any]]:
    empty = {"kind": "bbrf", "samples": 4000, "ready": True, "center": [1.5, 1.2],
             "lower": [1.6, 1.0], "upper": [1.4, 1.3], "empty": True, "maxcor_one": True,
             "box_volume": 0.0, "windows": 200, "flags": ["empty_box"]}
    unident = {"kind": "frisch-coloured", "samples": 900, "ready": True, "theta": [0.5, 1.0],
               "sigma_u": 0.2, "identifiable": False, "flags": []}
    waiting = {"kind": "rfs", "samples": 3, "ready": False,
               "reason": "waiting for 10 regressors", "theta": None}
    return [publication("plant/b-empty", "bbrf", T0 + 9, empty),
            publication("plant/c-unident", "frisch-coloured", T0 + 9, unident, errors=3,
                        codes={"bad_width": 3}),
            publication("plant/d-waiting", "rfs", T0 + 9, waiting)]


def recording() -> list[dict[str, Any]]:
    kinds = [k for k in ("bbrf", "rafs", "noisy-ar") if k in estimators.kinds()]
    pubs = []
    for i, kind in enumerate(kinds):
        pubs += recorded(kind, f"plant/a{i}-{kind}")
    pubs += edge_cases()
    return sorted(pubs, key=lambda b: b["time"])


def state_of(pubs: list[dict[str, Any]], **kw: Any) -> WatchState:
    state = WatchState(**kw)
    for body in pubs:
        state.add(body)
    return state


def table_row(frame: str, name: str) -> str:
    rows = [line for line in frame.splitlines() if line.startswith(name + " ")]
    assert len(rows) == 1, f"{name} not exactly once in\n{frame}"
    return rows[0]


# ------------------------------------------------------------------ frames
def test_frame_from_recorded_publications() -> None:
    pubs = recording()
    frame = render_frame(state_of(pubs), "plant/**", now=T0 + 10)
    names = sorted({b["name"] for b in pubs})
    assert f"{len(names)} sessions" in frame.splitlines()[0]
    assert f"{len(pubs)} updates" in frame.splitlines()[0]
    header = frame.splitlines()[1].split()
    assert header[:5] == ["name", "kind", "samples", "rate", "age"]
    assert "flags" in header and "errors" in header
    for name in names:
        row = table_row(frame, name)
        last = [b for b in pubs if b["name"] == name][-1]
        assert last["kind"] in row
        assert str(last["estimate"]["samples"]) in row
    fed = [b["name"] for b in pubs if b["name"].startswith("plant/a")]
    for name in set(fed):
        row = table_row(frame, name)
        assert "1000" in row and "100/s" in row     # 100 rows per 1-second publication
        assert any(ch in row for ch in BLOCKS)      # the trend sparkline


def test_frame_shows_flags_and_errors() -> None:
    frame = render_frame(state_of(edge_cases()), now=T0 + 10)
    assert "EMPTY" in table_row(frame, "plant/b-empty")
    row = table_row(frame, "plant/c-unident")
    assert "unidentifiable" in row and "3 bad_width" in row
    row = table_row(frame, "plant/d-waiting")
    assert "not-ready" in row and "waiting for 10 regressors" in row


def test_main_estimate_column() -> None:
    pubs = recording()
    frame = render_frame(state_of(pubs), now=T0 + 10)
    for body in pubs:
        est = body["estimate"]
        if est.get("center") is not None:
            assert "center=[" in table_row(frame, body["name"])
        elif est.get("theta") is not None:
            assert "theta=[" in table_row(frame, body["name"])


def test_age_column_counts_from_the_last_update() -> None:
    frame = render_frame(state_of(edge_cases()), now=T0 + 11.5)
    assert "2.5s" in table_row(frame, "plant/b-empty")


def test_one_session_chart() -> None:
    kind = "bbrf" if "bbrf" in estimators.kinds() else sorted(estimators.kinds())[0]
    pubs = recorded(kind, "solo")
    frame = render_frame(state_of(pubs), "solo", now=T0 + 10)
    chart = frame.split("\n\n", 1)[1].splitlines()
    assert chart[0].startswith(f"solo ({kind}): samples=1000")
    labelled = {line.split()[0] for line in chart[1:]}
    if kind == "bbrf":
        assert {"center[0]", "center[1]", "box_volume", "simplex_volume"} <= labelled
    for line in chart[1:]:
        assert any(ch in line for ch in BLOCKS)


def test_chart_for_a_named_session_among_many() -> None:
    pubs = recording()
    name = pubs[0]["name"]
    state = state_of(pubs, chart=name)
    frame = render_frame(state, now=T0 + 10)
    assert f"\n{name} (" in frame
    assert "\n\n" not in render_frame(state_of(pubs), now=T0 + 10)   # no chart by default


def test_spark_key_selects_the_trend() -> None:
    if "rafs" not in estimators.kinds():
        pytest.skip("rafs not registered")
    pubs = recorded("rafs", "dyn")
    state = state_of(pubs, spark="sigma_u")
    assert list(state.trails["dyn"]) == [b["estimate"]["sigma_u"] for b in pubs]
    assert "trend sigma_u" in render_frame(state, now=T0 + 10)
    assert pick(pubs[-1]["estimate"], "theta[1]") == pubs[-1]["estimate"]["theta"][1]
    assert pick(pubs[-1]["estimate"], "theta[9]") is None
    assert pick(pubs[-1]["estimate"], "nope") is None


def test_frame_fits_the_terminal() -> None:
    pubs = recording()
    frame = render_frame(state_of(pubs), now=T0 + 10, width=50, height=6)
    lines = frame.splitlines()
    assert all(len(line) <= 50 for line in lines)
    assert len(lines) <= 6
    assert "more sessions" in lines[-1]


def test_repeated_estimate_does_not_bend_the_rate() -> None:
    pubs = recorded(sorted(estimators.kinds())[0], "r", n_pubs=4)
    state = state_of(pubs)
    rate = state.rates["r"]
    state.add({**pubs[-1], "time": pubs[-1]["time"] + 60})   # a query reply, nothing new
    assert state.rates["r"] == rate
    assert len(state.trails["r"]) == 4


def test_history_seeds_rate_and_trend() -> None:
    pubs = recorded(sorted(estimators.kinds())[0], "h", n_pubs=6)
    history = [{"time": b["time"], "estimate": b["estimate"]} for b in pubs[:-1]]
    state = WatchState()
    state.add_history({"name": "h", "history": history})
    state.add(pubs[-1])
    assert state.rates["h"] == pytest.approx(100.0)
    assert len(state.trails["h"]) == 6


def test_waiting_frame() -> None:
    assert "waiting for estimate publications" in render_frame(WatchState(), "x/**")


# ------------------------------------------------------------------ sparklines
def test_sparkline() -> None:
    assert sparkline(range(8)) == BLOCKS
    assert sparkline([5, 5, 5]) == BLOCKS[3] * 3
    assert sparkline([1, None, float("nan"), 2]) == BLOCKS[0] + "  " + BLOCKS[-1]
    assert sparkline(range(100), 10) == sparkline(range(90, 100))
    assert sparkline([0, 1], ascii=True) == "_#"
    assert sparkline([]) == ""
    assert sparkline([None, None]) == "  "


# ------------------------------------------------------------------ the loop, with a fake client
class FakeClient:
    """get() answers from a recording; watch() replays publications on a thread."""

    def __init__(self, initial: list[dict[str, Any]], live: list[dict[str, Any]]) -> None:
        self.initial = initial
        self.live = live
        self.undeclared = threading.Event()
        self.history_asked: list[int] = []

    def get(self, keyexpr: str, *, history: int = 0) -> dict[str, dict[str, Any]]:
        self.history_asked.append(history)
        return {b["name"]: b for b in self.initial}

    def watch(self, keyexpr: str, callback: Any) -> Any:
        def replay() -> None:
            for body in self.live:
                callback(body)

        thread = threading.Thread(target=replay, daemon=True)
        thread.start()
        client = self

        class Sub:
            def undeclare(self) -> None:
                thread.join(5)
                client.undeclared.set()

        return Sub()


def args(**kw: Any) -> argparse.Namespace:
    base = {"keyexpr": "plant/**", "once": False, "duration": 0.6, "lines": False,
            "spark": None, "chart": None, "refresh": 0.1, "ascii": False}
    return argparse.Namespace(**{**base, **kw})


def test_run_watch_once_prints_one_frame() -> None:
    out = io.StringIO()
    client = FakeClient(edge_cases(), [])
    assert run_watch(client, args(once=True), out=out) == 0
    text = out.getvalue()
    assert text.count("frisch watch plant/**") == 1
    assert "EMPTY" in text and "unidentifiable" in text
    assert client.history_asked == [0, 60]           # a small match seeds the trends


def test_run_watch_follows_publications() -> None:
    pubs = recording()
    out = io.StringIO()
    client = FakeClient(edge_cases(), pubs)
    assert run_watch(client, args(), out=out) == 0
    assert client.undeclared.is_set()
    last = out.getvalue().strip().split("\n\n")[-1]
    for name in {b["name"] for b in pubs}:
        assert name in last
    assert f"{len(pubs) + 3} updates" in last


def test_run_watch_lines_mode() -> None:
    pubs = edge_cases()
    out = io.StringIO()
    assert run_watch(FakeClient([], pubs), args(lines=True, duration=0.3), out=out) == 0
    lines = out.getvalue().splitlines()
    assert [line.split()[0] for line in lines] == [b["name"] for b in pubs]
    assert "EMPTY" in lines[0]
