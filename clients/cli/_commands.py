"""The commands of ``frisch`` that talk to daemons one request at a time.

Each ``cmd_*`` takes the parsed arguments and returns the exit code; errors
from a daemon raise :class:`~frisch.clients.FrischError`, which
:func:`frisch.clients.cli.main` prints and turns into exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from frisch.clients import FrischError
from frisch.clients.view import fmt_number, render_table, run_watch, summary

from . import _feedcsv, _simulate
from ._common import client_from, parse_set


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
    print(render_table(("name", "kind", "daemon", "config"), rows) if rows else "no sessions")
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
        got = c.get(args.keyexpr, history=args.history, max_age=args.max_age,
                    bundle=args.bundle)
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
    print(render_table(("name", "kind", "estimate"), rows))
    if len(got) == 1 and args.verbose:
        est = next(iter(got.values()))["estimate"]
        for key in sorted(est):
            if key != "stream":
                print(f"  {key:<20} {fmt_number(est[key], 6)}")
    return 0


def _send(c, args: argparse.Namespace, chunk: np.ndarray) -> None:
    """Publish one chunk of rows (paced by ``--rate``), without waiting for the daemon."""
    if not args.rate:
        c.feed(args.name, chunk, batch=args.batch, wait=False)
        return
    # paced: one batch per tick
    step = max(1, min(args.batch, int(args.rate // 20) or 1))
    for start in range(0, chunk.shape[0], step):
        piece = chunk[start:start + step]
        c.feed(args.name, piece, batch=step, wait=False)
        time.sleep(piece.shape[0] / args.rate)


def cmd_feed(args: argparse.Namespace) -> int:
    with client_from(args) as c:
        t0 = time.perf_counter()
        rows = width = 0
        if args.csv:
            fh, size = _feedcsv.open_csv(args.csv)
            update, close = _feedcsv.progress_bar(
                _feedcsv.show_progress(args.no_progress), size, f"feed {args.name}")
            src = _feedcsv.CsvSource(fh, name=args.csv, columns=args.columns,
                                     chunk=max(args.batch, 1))
            try:
                for chunk in src:
                    _send(c, args, chunk)
                    rows += chunk.shape[0]
                    width = chunk.shape[1]
                    update(src.bytes_read, rows)
            except _feedcsv.CsvError as exc:
                raise SystemExit(str(exc)) from None
            finally:
                close()
                if fh is not sys.stdin.buffer:
                    fh.close()
        else:
            rng = np.random.default_rng(args.seed)
            kind = config = None
            if args.simulate == "session":
                info = c.config(args.name).get(args.name)
                if info is None:
                    raise FrischError("unknown_session", f"no session {args.name!r}")
                kind, config = info["kind"], info["config"]
            data = _simulate.rows_for(args.simulate, args.samples, rng, kind=kind, config=config)
            _send(c, args, data)
            rows, width = data.shape
        if not args.no_wait:
            c.wait_for(args.name, c.sent_rows(args.name), timeout=args.timeout * 10)
        dt = time.perf_counter() - t0
        stats = c.stats(args.name).get(args.name, {}).get("stream", {})
    acked = "" if args.no_wait else " (all accounted for by the daemon)"
    print(f"fed {rows} rows x {width} columns to {args.name} in {dt:.3f}s"
          f"{acked}; session: samples={stats.get('samples')} rejected={stats.get('rejected')} "
          f"errors={stats.get('errors')}")
    return 1 if stats.get("rejected") else 0


def cmd_watch(args: argparse.Namespace) -> int:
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
    print(render_table(("daemon", "mode", "sessions", "messages", "samples", "errors", "uptime",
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
    print(render_table(("group", "kind", "size", "us/update", "baseline", "baseline us/update",
                  "speedup", "note"), table))
    return 0
