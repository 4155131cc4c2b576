"""``frisch loadgen --scenario``: presets, overrides, checks (no zenoh: the runs are faked)."""

from __future__ import annotations

import argparse
from typing import Any

import pytest

from frisch.clients.cli import build_parser
from frisch.clients.cli._common import parse_set
from frisch.clients.loadgen import (
    SCENARIOS,
    LoadgenError,
    preset_namespace,
    render_scenario,
    run_scenario,
    scenario_list,
    scenario_result,
)
from frisch.clients.loadgen._results import held_figures

ISSUE_12_ROWS = {"monitoring", "query-half-load", "wildcard-busy", "wildcard-idle",
                 "ingest-1row", "ingest-batched", "sessions-10k"}


def _args(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(["loadgen", *argv])


def test_every_target_row_is_a_preset_and_listed() -> None:
    assert set(SCENARIOS) == ISSUE_12_ROWS
    text = scenario_list()
    for name in ISSUE_12_ROWS:
        assert name in text


def test_given_flags_override_the_preset_even_when_equal_to_the_default() -> None:
    sc = SCENARIOS["monitoring"]
    ns = preset_namespace(_args("--scenario", "monitoring"), sc, {})
    assert (ns.sessions, ns.rate, ns.duration, ns.query_rate, ns.watchers) == (
        200, 80_000.0, 120.0, 50.0, 2)
    assert parse_set(ns.set) == {"n": 3, "m": 20}
    # --watchers 1 is loadgen's default: given, it still wins over the preset's 2
    ns = preset_namespace(_args("--scenario", "monitoring", "--duration", "10",
                                "--watchers", "1", "--set", "m=40"), sc, {})
    assert (ns.duration, ns.watchers, ns.sessions) == (10.0, 1, 200)
    assert parse_set(ns.set) == {"n": 3, "m": 40}
    assert ns.scenario is None


def _fake_result(ns: argparse.Namespace) -> dict[str, Any]:
    p99 = 30.0 if ns.query_max_age == 0 else 8.0
    return {"lost": 0, "rate": ns.rate, "query_max_age": ns.query_max_age,
            "accounted_messages_per_s": 100_000.0,
            "query_latency_ms": {"p50": 1.0, "p99": p99, "max": 40.0},
            "query_service_ms": {"p99": 2.0}, "query_incomplete": 0,
            "baseline_query_latency_ms": {"p99": 5.0}, "query_p99_ratio": p99 / 5.0}


def test_run_scenario_runs_each_variant_and_checks_each_target() -> None:
    seen: list[argparse.Namespace] = []

    def run(ns: argparse.Namespace, _overrides: dict) -> dict[str, Any]:
        seen.append(ns)
        return _fake_result(ns)

    sr = run_scenario(_args("--scenario", "wildcard-busy", "--duration", "3"), parse_set, run)
    assert [(ns.query_max_age, ns.query_bundle) for ns in seen] == [
        (0.0, False), (0.5, False), (0.0, True), (0.5, True)]
    assert all(ns.duration == 3.0 and ns.sessions == 1000 and ns.query_target == "all"
               for ns in seen)
    res = scenario_result(sr)
    by = {(c["variant"], c["check"]): c for c in res["checks"]}
    assert by[("exact", "exact: query p99 ms")]["pass"] is False          # 30 > 20
    assert by[("max_age=0.5", "max_age=0.5: query p99 ms")]["pass"] is True  # 8 <= 10
    assert res["passed"] is False
    table = render_scenario(res)
    assert "MISS" in table and "pass" in table and "<= 20 ms" in table
    assert "raw queryable p99 5.00 ms" in table


def test_query_half_load_measures_the_maximum_first_unless_rate_is_given() -> None:
    seen: list[argparse.Namespace] = []

    def run(ns: argparse.Namespace, _overrides: dict) -> dict[str, Any]:
        seen.append(ns)
        return _fake_result(ns)

    run_scenario(_args("--scenario", "query-half-load", "--duration", "4"), parse_set, run)
    assert len(seen) == 2 and seen[0].rate == 0.0 and seen[0].query_rate == 0.0
    assert seen[1].rate == 50_000 and seen[1].query_rate == 200.0
    seen.clear()
    run_scenario(_args("--scenario", "query-half-load", "--rate", "1234"), parse_set, run)
    assert len(seen) == 1 and seen[0].rate == 1234.0


def test_unknown_scenario() -> None:
    with pytest.raises(LoadgenError, match="unknown scenario"):
        run_scenario(_args("--scenario", "nope"), parse_set, lambda *_: {})


def test_held_figures_use_the_steady_window() -> None:
    # t0 = 0, 10 s at 1000 msg/s asked; the daemon ramps up in the first second
    readings = [(0.0, 0, 0, 0), (0.5, 100, 100, 0), (1.0, 600, 600, 1)]
    readings += [(1.0 + k, 600 + 900 * k, 600 + 900 * k, 1 + 2 * k) for k in range(1, 10)]
    h = held_figures(readings, t0=0.0, duration=10.0, rate=1000.0)
    assert h["held_messages_per_s"] == pytest.approx(900.0)
    assert h["held_fraction"] == pytest.approx(0.9)
    assert h["held_backpressure_waits"] == 18
    assert held_figures(readings[:1], 0.0, 10.0, 1000.0)["held_fraction"] is None


def test_no_baseline_overrides_a_preset_that_asks_for_one() -> None:
    """A 10-minute soak of ``monitoring`` without its raw-zenoh rerun of the same length."""
    sc = SCENARIOS["monitoring"]
    assert preset_namespace(_args("--scenario", "monitoring"), sc, {}).baseline is True
    ns = preset_namespace(_args("--scenario", "monitoring", "--no-baseline", "--duration", "600"),
                          sc, {})
    assert ns.baseline is False and ns.duration == 600.0 and ns.sessions == 200
