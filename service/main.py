"""``frischd`` command line."""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import frisch

from . import logs
from .config import DEFAULT_LISTEN, ConfigError, DaemonConfig, parse_zenoh_item
from .daemon import Daemon
from .snapshot import SnapshotLocked

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
STOP_TIMEOUT = 30.0   # seconds: a stop that takes longer ends the process (exit status 1)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="frischd",
        description="Frisch daemon: errors-in-variables estimator sessions over zenoh. "
                    f"Without flags: a zenoh peer on {DEFAULT_LISTEN}, multicast scouting off. "
                    "zenoh's own logs: RUST_LOG=info (or debug) frischd.")
    p.add_argument("--version", action="version", version=version_text())
    p.add_argument("--config", help="JSON config file (keys as in the README); flags override it")
    p.add_argument("--mode", choices=("peer", "router", "client"), help="zenoh mode (peer)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help=f"listen endpoint, repeatable ({DEFAULT_LISTEN})")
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
                   help="serve Prometheus metrics on http://HOST:PORT/metrics, IPv4 or IPv6 "
                        "(127.0.0.1:9464, [::1]:9464; off)")
    p.add_argument("--metrics-estimates", metavar="KEYEXPR",
                   help="export the estimates of the sessions matching KEYEXPR (relative to "
                        "the prefix, e.g. 'plant-a/**') as frisch_estimate gauges (off)")
    p.add_argument("--metrics-estimates-limit", type=int, metavar="N",
                   help="at most N frisch_estimate series per scrape (10000)")
    p.add_argument("--limit", action="append", metavar="NAME=VALUE",
                   help="override a limit, repeatable, e.g. --limit max_sessions=1000")
    p.add_argument("--zenoh-config", metavar="FILE",
                   help="zenoh JSON5 config file to start from (default: $ZENOH_CONFIG)")
    p.add_argument("--zenoh", action="append", metavar="KEY=VALUE",
                   help="passthrough zenoh config key, VALUE in JSON5, repeatable, e.g. "
                        "--zenoh transport/link/tx/lease=5000 --zenoh "
                        "'scouting/gossip={enabled: false}'")
    p.add_argument("--malloc-trim-interval", type=float, metavar="SECONDS",
                   help="seconds between glibc malloc_trim(0) calls, which hand freed heap "
                        "pages back to the kernel; 0 disables (10)")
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
    if args.malloc_trim_interval is not None:
        cfg.malloc_trim_interval = args.malloc_trim_interval
    if args.metrics is not None:
        cfg.metrics = args.metrics
    if args.metrics_estimates is not None:
        cfg.metrics_estimates = args.metrics_estimates
    if args.metrics_estimates_limit is not None:
        cfg.metrics_estimates_limit = args.metrics_estimates_limit
    for item in args.limit or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--limit expects NAME=VALUE with a known limit name, got {item!r}")
        cfg.limits.set_from_text(key.strip(), value.strip())
    if args.zenoh_config:
        cfg.zenoh_config_file = args.zenoh_config
    for item in args.zenoh or []:
        key, value = parse_zenoh_item(item)
        cfg.zenoh[key] = value
    if args.log_level:
        cfg.log_level = args.log_level
    if args.demo:
        cfg.demo = True
    return cfg


@contextlib.contextmanager
def stop_signals(*, restore: bool = True) -> Iterator[int]:
    """SIGINT/SIGTERM -> one byte on a pipe; yields the pipe's read end.

    The Python-level handler does nothing at all: the interpreter's C handler
    writes the signal number to the wakeup fd (``signal.set_wakeup_fd``, an
    async-signal-safe ``write``), and the main thread waits on the pipe with
    ``select``. No lock, no ``Event``: a handler cannot re-enter anything, so a
    burst of any number of signals cannot deadlock (``Event.set`` in a handler
    did, issue 14). Repeated signals while stopping are ignored: the stop
    already under way finishes and writes the stop snapshot. At exit the old
    handlers come back, or with ``restore=False`` (the daemon's process, about
    to exit) SIGINT/SIGTERM stay ignored, so a late signal of a burst cannot
    turn a clean stop into a death by signal.
    """
    rfd, wfd = os.pipe()
    for fd in (rfd, wfd):
        os.set_blocking(fd, False)
    old_handlers = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    old_wakeup = signal.set_wakeup_fd(wfd, warn_on_full_buffer=False)
    try:
        for sig in STOP_SIGNALS:
            signal.signal(sig, _ignore_signal)
        yield rfd
    finally:
        for sig, handler in old_handlers.items():
            signal.signal(sig, (handler if handler is not None else signal.SIG_DFL) if restore
                          else signal.SIG_IGN)
        signal.set_wakeup_fd(old_wakeup)
        os.close(rfd)
        os.close(wfd)


def _ignore_signal(signum, frame) -> None:  # noqa: ARG001
    """Installed so SIGINT/SIGTERM do not kill the process; the wakeup fd does the work."""


def wait_for_stop_signal(rfd: int, poll: float = 1.0) -> int:
    """Block until a stop signal's byte arrives on ``rfd``; returns the signal number."""
    while True:
        ready, _, _ = select.select([rfd], [], [], poll)
        if ready:
            try:
                data = os.read(rfd, 64)
            except BlockingIOError:
                continue
            for signum in data:          # the wakeup fd gets every handled signal's number
                if signum in STOP_SIGNALS:
                    return signum


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return str(signum)


def _stop_watchdog(timeout: float) -> threading.Event:
    """A stop that has not finished after ``timeout`` seconds ends the process."""
    done = threading.Event()

    def watch() -> None:
        if not done.wait(timeout):
            logs.log("stop_timeout", "error", seconds=timeout,
                     message="stop did not finish in time; exiting")
            os._exit(1)

    threading.Thread(target=watch, name="frischd-stop-watchdog", daemon=True).start()
    return done


def start_demo(cfg: DaemonConfig) -> subprocess.Popen:
    """``--demo``: the ``frisch demo`` client as a child process on the daemon's endpoint.

    The demo is a client like any other (it creates sessions, feeds and queries
    them over zenoh), so it runs as one; its output goes to the daemon's stdout.
    """
    endpoint = (cfg.listen or cfg.connect)[0]
    cmd = [sys.executable, "-m", "frisch.clients.cli", "demo", "--connect", endpoint,
           "--prefix", cfg.prefix]
    if cfg.zenoh_config_file:
        cmd += ["--zenoh-config", cfg.zenoh_config_file]
    # its own process group: a Ctrl-C reaches the daemon, which then stops the demo
    return subprocess.Popen(cmd, start_new_session=True)


def stop_demo(proc: subprocess.Popen, timeout: float = 3.0) -> None:
    proc.terminate()
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout)


def version_text() -> str:
    """``frischd 0.2.0 (wire 1, zenoh 1.10.2)``."""
    from frisch import wire

    from .daemon import ZENOH_VERSION

    return f"%(prog)s {frisch.__version__} (wire {wire.VERSION}, zenoh {ZENOH_VERSION})"


def init_zenoh_log(default: str = "error") -> None:
    """zenoh's own logs, as in zenoh's examples: ``RUST_LOG`` if set, else ``default``."""
    import zenoh

    try:
        zenoh.init_log_from_env_or(default)
    except Exception:      # already initialised (an embedding process): keep its choice
        pass


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    init_zenoh_log()
    try:
        cfg = config_from_args(args)
        cfg.validate()
        cfg.check_paths()          # a snapshot in a missing directory: refused at start
    except (ConfigError, ValueError, OSError) as exc:
        print(f"frischd: {exc}", file=sys.stderr)
        return 2
    logs.install_handler(level=cfg.log_level)
    with stop_signals(restore=False) as wakeup:
        daemon = Daemon(cfg)
        try:
            daemon.start()
        except SnapshotLocked as exc:
            logs.log("start_failed", "error", code="snapshot_locked", message=str(exc))
            print(f"frischd: cannot start: {exc}", file=sys.stderr)
            return 2
        except Exception as exc:
            logs.log("start_failed", "error", message=str(exc))
            print(f"frischd: cannot start: {exc}", file=sys.stderr)
            return 1
        demo = None
        try:
            if cfg.demo:
                demo = start_demo(cfg)
            signum = wait_for_stop_signal(wakeup)
            logs.log("stop_signal", signal=_signal_name(signum))
        finally:
            t0 = time.monotonic()
            done = _stop_watchdog(STOP_TIMEOUT)
            try:
                if demo is not None:
                    stop_demo(demo)
                daemon.stop()
            finally:
                done.set()
            logs.log("stopped", seconds=f"{time.monotonic() - t0:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
