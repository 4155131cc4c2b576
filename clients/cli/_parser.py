"""The ``frisch`` parser, one subcommand per ``cmd_*``, and :func:`main` (exit codes)."""

from __future__ import annotations

import argparse
import os
import sys

import frisch
from frisch import wire
from frisch.clients import FrischError
from frisch.clients.view import add_watch_arguments

from . import _simulate
from ._commands import (
    cmd_bench,
    cmd_config,
    cmd_create,
    cmd_delete,
    cmd_feed,
    cmd_get,
    cmd_kinds,
    cmd_list,
    cmd_reset,
    cmd_status,
    cmd_watch,
)
from ._common import common_parser
from ._demo import add_demo_command
from ._loadgen import add_loadgen_command
from ._plot import add_plot_command


def build_parser() -> argparse.ArgumentParser:
    """Every ``frisch`` subcommand; each sets ``func``, the ``cmd_*`` that runs it."""
    common = common_parser()
    p = argparse.ArgumentParser(prog="frisch", description="Frisch client: sessions, feeds, "
                                "estimates, live views, benchmarks and load tests. zenoh's own "
                                "logs: RUST_LOG=info (or debug) frisch ...")
    p.add_argument("--version", action="version", version=version_text())
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("create", parents=[common], help="create a session")
    s.add_argument("name")
    s.add_argument("--kind", required=True)
    s.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="config value, JSON where it parses (--set noise_cov=[0.3,0.3,0.3])")
    s.add_argument("--exist-ok", action="store_true",
                   help="succeed if the session exists with the same kind and config")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_create)

    for name, func, text in (("delete", cmd_delete, "delete sessions"),
                             ("reset", cmd_reset, "forget a session's samples, keep its config")):
        s = sub.add_parser(name, parents=[common], help=text)
        s.add_argument("names", nargs="+", metavar="NAME")
        s.set_defaults(func=func)

    s = sub.add_parser("list", parents=[common], help="list sessions (kind, config, daemon)")
    s.add_argument("keyexpr", nargs="?", default="**")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_list)

    s = sub.add_parser("config", parents=[common], help="one session's kind and config")
    s.add_argument("name")
    s.set_defaults(func=cmd_config)

    s = sub.add_parser("get", parents=[common], help="current estimates of matching sessions")
    s.add_argument("keyexpr")
    s.add_argument("--json", action="store_true",
                   help='JSON list of {"name", "kind", "estimate"}')
    s.add_argument("--history", type=int, default=0, metavar="N",
                   help="include the session's last N published estimates")
    s.add_argument("--max-age", type=float, default=0.0, metavar="SECONDS",
                   help="accept estimates built up to SECONDS ago (cheap wildcards over busy "
                        "sessions; default 0: exact)")
    s.add_argument("--bundle", action="store_true",
                   help="one reply per daemon carrying every matching session (?bundle)")
    s.add_argument("-v", "--verbose", action="store_true", help="every key of a single estimate")
    s.set_defaults(func=cmd_get)

    s = sub.add_parser("feed", parents=[common], help="publish rows to a session")
    s.add_argument("name")
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--csv", metavar="FILE",
                     help="one row per line, comma- or semicolon-separated, optional header, "
                          "streamed in chunks ('-': stdin)")
    src.add_argument("--simulate", choices=_simulate.scenario_names(),
                     help="synthetic data from a paper's model ('session': the session's kind)")
    s.add_argument("--samples", type=int, default=10_000, help="rows to simulate (10000)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--batch", type=int, default=1000, help="rows per message (1000)")
    s.add_argument("--rate", type=float, default=0.0, help="rows per second (0: no pacing)")
    s.add_argument("--no-wait", action="store_true",
                   help="return once published, without waiting for the daemon's count")
    s.add_argument("--columns", metavar="C1,C2,...",
                   help="--csv: the columns to feed, in order, by header name or 0-based index "
                        "(default: every numeric column but a timestamp)")
    s.add_argument("--no-progress", action="store_true",
                   help="--csv: no progress bar (it only shows on a terminal anyway)")
    s.set_defaults(func=cmd_feed)

    s = sub.add_parser("watch", parents=[common], help="live view of estimate updates")
    s.add_argument("keyexpr")
    add_watch_arguments(s)
    s.set_defaults(func=cmd_watch)

    s = sub.add_parser("status", parents=[common], help="daemons' counters")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_status)

    s = sub.add_parser("kinds", help="estimator kinds and their config keys")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_kinds)

    s = sub.add_parser("bench", help="estimator micro-benchmarks against reference formulations")
    s.add_argument("--quick", action="store_true", help="fewer sizes, shorter timings")
    s.add_argument("--only", metavar="KINDS", help="comma-separated kinds or groups")
    s.add_argument("--seconds", type=float, default=0.3, help="timing budget per measurement")
    s.add_argument("--json", action="store_true",
                   help="rows of kind, size, us_per_update, baseline_us_per_update, ratio")
    s.set_defaults(func=cmd_bench)

    add_demo_command(sub, common)
    add_loadgen_command(sub, common)
    add_plot_command(sub, common)
    return p


def version_text() -> str:
    """``frisch 0.2.0 (wire 1, zenoh 1.10.2)``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        zv = version("eclipse-zenoh")
    except PackageNotFoundError:
        zv = "unknown"
    return f"%(prog)s {frisch.__version__} (wire {wire.VERSION}, zenoh {zv})"


def init_zenoh_log(default: str = "error") -> None:
    """zenoh's own logs as in zenoh's examples: ``RUST_LOG`` when set, else ``default``."""
    import zenoh

    try:
        zenoh.init_log_from_env_or(default)
    except Exception:       # initialised already: keep that choice
        pass


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit code (error replies and bad values: 2, printed to stderr)."""
    args = build_parser().parse_args(argv)
    init_zenoh_log()
    try:
        return int(args.func(args) or 0)
    except FrischError as exc:
        print(f"frisch: {exc.code}: {exc.message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:             # `frisch ... | head`: the reader went away
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except ValueError as exc:
        print(f"frisch: {exc}", file=sys.stderr)
        return 2
