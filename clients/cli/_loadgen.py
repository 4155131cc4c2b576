"""``frisch loadgen``: run :class:`frisch.clients.loadgen.LoadGen`, print its report or JSON."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from frisch.clients.loadgen import (
    LoadGen,
    LoadgenError,
    WorkerError,
    add_arguments,
    finite_or_none,
    render_report,
    render_scenario,
    run_scenario,
    scenario_list,
    scenario_result,
)

from ._common import parse_set


def cmd_scenario(args: argparse.Namespace) -> int:
    """``--scenario NAME``: exit 0 when every target is met, 1 when one is missed."""
    if args.scenario == "list":
        print(scenario_list())
        return 0

    def run(ns: argparse.Namespace, overrides: dict[str, Any]) -> dict[str, Any]:
        r = LoadGen(ns, overrides).run()
        return {k: finite_or_none(v) for k, v in r.items()}

    def note(text: str) -> None:
        if not args.json:
            print(text, file=sys.stderr, flush=True)

    try:
        res = scenario_result(run_scenario(args, parse_set, run, note))
    except (LoadgenError, WorkerError, RuntimeError, TimeoutError) as exc:
        print(f"frisch loadgen: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res))
    else:
        print(render_scenario(res))
    return 0 if res["passed"] else 1


def cmd_loadgen(args: argparse.Namespace) -> int:
    """Exit 0; 1 when rows were lost; 2 when the run could not be made."""
    if args.scenario:
        return cmd_scenario(args)
    try:
        result = LoadGen(args, parse_set(args.set)).run()
    except (LoadgenError, WorkerError, RuntimeError, TimeoutError) as exc:
        print(f"frisch loadgen: {exc}", file=sys.stderr)
        return 2
    result = {k: finite_or_none(v) for k, v in result.items()}
    if args.json:
        print(json.dumps(result))
    else:
        print(render_report(result))
    return 1 if result.get("lost") else 0


def add_loadgen_command(subparsers: Any, common: argparse.ArgumentParser) -> None:
    """``frisch loadgen [--sessions N] [--rate R] ...`` (flags: :func:`add_arguments`)."""
    s = subparsers.add_parser(
        "loadgen", parents=[common], help="load test a daemon: throughput, loss, latencies",
        description="Create sessions, publish synthetic data at a rate while querying and "
                    "watching, then report throughput, loss (exactly 0 when nothing is dropped),"
                    " query and estimate-update latency, daemon CPU and RSS.")
    add_arguments(s)
    s.set_defaults(func=cmd_loadgen)
