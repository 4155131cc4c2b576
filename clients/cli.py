"""``frisch``: the command-line client.

Every command takes ``--connect ENDPOINT`` and ``--prefix``; extra command
modules (``loadgen``, ``plot``) register themselves through ``register(sub,
common)`` when present.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
from typing import Any

import numpy as np

from frisch import wire
from frisch.wire.summary import fmt_number, summary

from . import simulate
from .client import DEFAULT_ENDPOINT, Client, FrischError
from .table import render
from .watch_view import add_watch_arguments

EXTRA_COMMANDS = ("frisch.clients.loadgen", "frisch.clients.plot")


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """``--set key=value``: JSON where it parses (numbers, lists, true), else a string."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set expects key=value, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def client_from(args: argparse.Namespace) -> Client:
    return Client(args.connect, prefix=args.prefix, timeout=args.timeout,
                  zenoh_config_file=args.zenoh_config or None)


# --------------------------------------------------------------------- commands
def cmd_create(args: argparse.Namespace) -> int:
    with client_from(args) as c:
        reply = c.create(args.name, args.kind, exist_ok=args.exist_ok, **parse_set(args.set))
    print(json.dumps(reply if args.json else reply["config"], indent=None if args.json else 2))
    return 0


def cmd_delete(args: argparse.Namespace) -> int:
    with client_from(args) as c:
        for name in args.names:
            c.delete(name)
            print(f"deleted {name}")
    return 0


def cmd_reset(args: argparse.Namespace) -> int:
    with client_from(args) as c:
        for name in args.names:
            c.reset(name)
            print(f"reset {name}")
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    with client_from(args) as c:
        sessions = c.config(args.keyexpr)
    if args.json:
        print(json.dumps([{"name": n, "kind": s["kind"], "config": s["config"],
                           "daemon": s.get("daemon")} for n, s in sorted(sessions.items())]))
        return 0
    rows = [(n, s["kind"], s.get("daemon", ""), json.dumps(s["config"], separators=(",", ":")))
            for n, s in sorted(sessions.items())]
    print(render(("name", "kind", "daemon", "config"), rows) if rows else "no sessions")
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    with client_from(args) as c:
        sessions = c.config(args.name)
    if args.name not in sessions:
        raise FrischError("unknown_session", f"no session {args.name!r}")
    print(json.dumps(sessions[args.name], indent=2))
    return 0


def cmd_get(args: argparse.Namespace) -> int:
    with client_from(args) as c:
        got = c.get(args.keyexpr, history=args.history, max_age=args.max_age)
    if args.json:
        out = []
        for name in sorted(got):
            item = {"name": name, "kind": got[name]["kind"], "estimate": got[name]["estimate"]}
            if "history" in got[name]:
                item["history"] = got[name]["history"]
            out.append(item)
        print(json.dumps(out))
        return 0
    if not got:
        print(f"no session matches {args.keyexpr!r}")
        return 1
    rows = [(name, got[name]["kind"], summary(got[name]["estimate"])) for name in sorted(got)]
    print(render(("name", "kind", "estimate"), rows))
    if len(got) == 1 and args.verbose:
        est = next(iter(got.values()))["estimate"]
        for key in sorted(est):
            if key != "stream":
                print(f"  {key:<20} {fmt_number(est[key], 6)}")
    return 0


def _read_csv(path: str) -> np.ndarray:
    src = sys.stdin if path == "-" else open(path, encoding="utf-8")  # noqa: SIM115
    try:
        rows = []
        first = True
        for lineno, line in enumerate(src, 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            fields = [f.strip() for f in line.replace(";", ",").split(",")]
            try:
                rows.append([float(f) for f in fields])
            except ValueError:
                if first:              # the first line may be a header
                    first = False
                    continue
                raise SystemExit(f"{path}:{lineno}: not a number in {line!r}") from None
            first = False
    finally:
        if src is not sys.stdin:
            src.close()
    if not rows:
        raise SystemExit(f"{path}: no rows")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        raise SystemExit(f"{path}: rows have different numbers of columns: {sorted(widths)}")
    return np.array(rows, dtype=np.float64)


def cmd_feed(args: argparse.Namespace) -> int:
    with client_from(args) as c:
        if args.csv:
            data = _read_csv(args.csv)
        else:
            rng = np.random.default_rng(args.seed)
            kind = config = None
            if args.simulate == "session":
                info = c.config(args.name).get(args.name)
                if info is None:
                    raise FrischError("unknown_session", f"no session {args.name!r}")
                kind, config = info["kind"], info["config"]
            data = simulate.rows_for(args.simulate, args.samples, rng, kind=kind, config=config)
        t0 = time.perf_counter()
        if args.rate:
            # paced: one batch per tick, bounded by the data size
            step = max(1, min(args.batch, int(args.rate // 20) or 1))
            for start in range(0, data.shape[0], step):
                c.feed(args.name, data[start:start + step], batch=step, wait=False)
                time.sleep(step / args.rate)
            if not args.no_wait:
                c.wait_for(args.name, c._seq[args.name], timeout=args.timeout * 10)
        else:
            c.feed(args.name, data, batch=args.batch, wait=not args.no_wait,
                   timeout=args.timeout * 10)
        dt = time.perf_counter() - t0
        stats = c.stats(args.name).get(args.name, {}).get("stream", {})
    acked = "" if args.no_wait else " (all accounted for by the daemon)"
    print(f"fed {data.shape[0]} rows x {data.shape[1]} columns to {args.name} in {dt:.3f}s"
          f"{acked}; session: samples={stats.get('samples')} rejected={stats.get('rejected')} "
          f"errors={stats.get('errors')}")
    return 1 if stats.get("rejected") else 0


def cmd_watch(args: argparse.Namespace) -> int:
    from .watch_view import run_watch

    with client_from(args) as c:
        return run_watch(c, args)


def cmd_status(args: argparse.Namespace) -> int:
    with client_from(args) as c:
        daemons = c.status()
    if args.json:
        print(json.dumps(daemons))
        return 0
    if not daemons:
        print("no daemon answered")
        return 1
    rows = [(d["id"], d["mode"], d["sessions"], d["counters"]["messages"],
             d["counters"]["samples"], d["counters"]["errors"], f"{d['uptime']:.0f}s",
             ",".join(d["owns"])) for d in daemons]
    print(render(("daemon", "mode", "sessions", "messages", "samples", "errors", "uptime",
                  "owns"), rows))
    return 0


def cmd_kinds(args: argparse.Namespace) -> int:
    from frisch import estimators

    info = estimators.kinds()
    if args.json:
        print(json.dumps(info))
        return 0
    for kind, entry in info.items():
        print(f"{kind}: {entry['summary']}\n  rows: {entry['columns']}")
        for key, spec in entry["config"].items():
            default = "required" if spec.get("required") else f"default {spec.get('default')!r}"
            print(f"  --set {key}=...  ({default}){'  ' + spec['doc'] if spec.get('doc') else ''}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from frisch.estimators.bench import all_cases, run_cases

    cases = all_cases(quick=args.quick, only=args.only)
    if not cases:
        print("no benchmark cases")
        return 1

    def progress(case):
        if not args.json:
            print(f"  timing {case.kind} {case.size} ...", file=sys.stderr, flush=True)

    rows = run_cases(cases, min_seconds=args.seconds, progress=progress)
    if args.json:
        print(json.dumps(rows))
        return 0
    table = [(r["group"], r["kind"], r["size"], f"{r['us_per_update']:.2f}",
              r["baseline"] or "-",
              "-" if r["baseline_us_per_update"] is None else f"{r['baseline_us_per_update']:.2f}",
              "-" if r["ratio"] is None else f"{r['ratio']:.1f}x", r["note"]) for r in rows]
    print(render(("group", "kind", "size", "us/update", "baseline", "baseline us/update",
                  "speedup", "note"), table))
    return 0


# ---------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--connect", default=DEFAULT_ENDPOINT, metavar="ENDPOINT",
                        help=f"zenoh endpoint of a daemon or router ({DEFAULT_ENDPOINT})")
    common.add_argument("--prefix", default=wire.DEFAULT_PREFIX, help="key prefix (frisch)")
    common.add_argument("--timeout", type=float, default=5.0, help="query timeout, seconds")
    common.add_argument("--zenoh-config", metavar="FILE", default="",
                        help="zenoh JSON5 config to start from (credentials, TLS); "
                             "--connect and client mode are applied on top")
    p = argparse.ArgumentParser(prog="frisch", description="Frisch client: sessions, feeds, "
                                "estimates, live views, benchmarks and load tests.")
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
    s.add_argument("-v", "--verbose", action="store_true", help="every key of a single estimate")
    s.set_defaults(func=cmd_get)

    s = sub.add_parser("feed", parents=[common], help="publish rows to a session")
    s.add_argument("name")
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--csv", metavar="FILE", help="one row per line, comma-separated ('-': stdin)")
    src.add_argument("--simulate", choices=simulate.scenario_names(),
                     help="synthetic data from a paper's model ('session': the session's kind)")
    s.add_argument("--samples", type=int, default=10_000, help="rows to simulate (10000)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--batch", type=int, default=1000, help="rows per message (1000)")
    s.add_argument("--rate", type=float, default=0.0, help="rows per second (0: no pacing)")
    s.add_argument("--no-wait", action="store_true",
                   help="return once published, without waiting for the daemon's count")
    s.set_defaults(func=cmd_feed)

    s = sub.add_parser("watch", parents=[common], help="live view of estimate updates")
    s.add_argument("keyexpr")
    s.add_argument("--once", action="store_true", help="print one frame and exit")
    s.add_argument("--duration", type=float, default=0.0, help="stop after SECONDS (0: never)")
    s.add_argument("--lines", action="store_true", help="one line per update instead of a table")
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

    for modname in EXTRA_COMMANDS:
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            continue
        mod.register(sub, common)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
