"""``frischd`` command line."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

from . import logs
from .config import DaemonConfig
from .daemon import Daemon


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="frischd",
        description="Frisch daemon: errors-in-variables estimator sessions over zenoh. "
                    "Without flags: a zenoh peer on tcp/127.0.0.1:7447, multicast scouting off.")
    p.add_argument("--config", help="JSON config file (keys as in the README); flags override it")
    p.add_argument("--mode", choices=("peer", "router", "client"), help="zenoh mode (peer)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="listen endpoint, repeatable (tcp/127.0.0.1:7447)")
    p.add_argument("--no-listen", action="store_true", help="do not listen (client mode, tests)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="connect endpoint, repeatable (e.g. a router)")
    p.add_argument("--prefix", help="key prefix (frisch)")
    p.add_argument("--id", help="daemon id in the key space (hostname-pid)")
    p.add_argument("--owns", action="append", metavar="KEYEXPR",
                   help="session names this daemon owns, repeatable (**)")
    p.add_argument("--publish-interval", type=float, metavar="SECONDS",
                   help="estimate publication period per session; 0 disables (0.1)")
    p.add_argument("--history", type=int, help="estimates kept per session (100)")
    p.add_argument("--snapshot", metavar="FILE",
                   help="snapshot file: restored on start, written periodically, on request "
                        "and on SIGTERM/SIGINT (off)")
    p.add_argument("--snapshot-interval", type=float, metavar="SECONDS",
                   help="seconds between periodic snapshots; 0 = only on stop/request (30)")
    p.add_argument("--metrics", metavar="HOST:PORT",
                   help="serve Prometheus text metrics on http://HOST:PORT/metrics (off)")
    p.add_argument("--limit", action="append", metavar="NAME=VALUE",
                   help="override a limit, repeatable, e.g. --limit max_sessions=1000")
    p.add_argument("--zenoh-config", metavar="FILE", help="zenoh JSON5 config file to start from")
    p.add_argument("--zenoh", action="append", metavar="KEY=JSON",
                   help="passthrough zenoh config key, e.g. transport/auth/usrpwd/user='\"a\"'")
    p.add_argument("--log-level", choices=("debug", "info", "warn", "error"))
    p.add_argument("--demo", action="store_true",
                   help="also create demo sessions, feed them and print live estimates")
    return p


def config_from_args(args: argparse.Namespace) -> DaemonConfig:
    cfg = DaemonConfig.load(args.config) if args.config else DaemonConfig()
    if args.mode:
        cfg.mode = args.mode
    if args.listen:
        cfg.listen = args.listen
    if args.no_listen:
        cfg.listen = []
    if args.connect:
        cfg.connect = args.connect
    if args.prefix:
        cfg.prefix = args.prefix
    if args.id:
        cfg.id = args.id
    if args.owns:
        cfg.owns = args.owns
    if args.publish_interval is not None:
        cfg.publish_interval = args.publish_interval
    if args.history is not None:
        cfg.history = args.history
    if args.snapshot is not None:
        cfg.snapshot = args.snapshot
    if args.snapshot_interval is not None:
        cfg.snapshot_interval = args.snapshot_interval
    if args.metrics is not None:
        cfg.metrics = args.metrics
    for item in args.limit or []:
        key, sep, value = item.partition("=")
        current = getattr(cfg.limits, key, None) if not key.startswith("_") else None
        if not sep or not isinstance(current, (int, float)):
            raise ValueError(f"--limit expects NAME=VALUE with a known limit name, got {item!r}")
        try:
            setattr(cfg.limits, key, int(float(value)) if isinstance(current, int)
                    else float(value))
        except ValueError:
            raise ValueError(f"--limit {key}: not a number: {value!r}") from None
    if args.zenoh_config:
        cfg.zenoh_config_file = args.zenoh_config
    for item in args.zenoh or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--zenoh expects KEY=JSON, got {item!r}")
        try:
            cfg.zenoh[key] = json.loads(value)
        except json.JSONDecodeError:
            cfg.zenoh[key] = value
    if args.log_level:
        cfg.log_level = args.log_level
    if args.demo:
        cfg.demo = True
    return cfg


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        cfg.validate()
    except (ValueError, OSError) as exc:
        print(f"frischd: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum, frame):  # noqa: ARG001
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    daemon = Daemon(cfg)
    try:
        daemon.start()
    except Exception as exc:
        logs.log("start_failed", "error", message=str(exc))
        print(f"frischd: cannot start: {exc}", file=sys.stderr)
        return 1
    demo = None
    try:
        if cfg.demo:
            from .demo import Demo

            demo = Demo(daemon)
            demo.start()
        while not stop.wait(0.5):
            pass
    finally:
        if demo is not None:
            demo.stop()
        daemon.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
