"""The flags of ``frisch loadgen`` and their bounds: ``add_arguments`` and ``validate``.

``frisch.clients.cli`` adds the subcommand and calls ``add_arguments``
on it; ``validate`` checks the parsed values against the bounds before the
run starts anything.
"""

from __future__ import annotations

import argparse
from typing import Any

from ._setup import LoadgenError

MAX_DURATION = 3600.0
MAX_SESSIONS = 100_000
MAX_PUBLISHERS = 64            # = the daemon's default max_publishers_per_session
MAX_WATCHERS = 256


def validate(a: argparse.Namespace) -> None:
    """Raise ``LoadgenError`` for the first flag value out of its bounds."""
    checks = [
        (1 <= a.sessions <= MAX_SESSIONS, f"--sessions must be in [1, {MAX_SESSIONS}]"),
        (a.rows >= 1, "--rows must be >= 1"),
        (a.rate >= 0, "--rate must be >= 0"),
        (0 < a.duration <= MAX_DURATION, f"--duration must be in (0, {MAX_DURATION:.0f}]"),
        (1 <= a.publishers <= MAX_PUBLISHERS, f"--publishers must be in [1, {MAX_PUBLISHERS}]"),
        (a.query_rate >= 0, "--query-rate must be >= 0"),
        (0 <= a.query_max_age <= 3600, "--query-max-age must be in [0, 3600] seconds"),
        (a.query_connect is None or "/" in a.query_connect,
         "--query-connect must be a zenoh endpoint such as tcp/127.0.0.1:7447"),
        (0 <= a.watchers <= MAX_WATCHERS, f"--watchers must be in [0, {MAX_WATCHERS}]"),
        (a.max_messages >= 1, "--max-messages must be >= 1"),
        (a.create_window >= 1, "--create-window must be >= 1"),
    ]
    for ok, message in checks:
        if not ok:
            raise LoadgenError(message)


def given_flags(a: argparse.Namespace) -> set[str]:
    """The ``dest`` of every loadgen flag given on the command line (not defaulted)."""
    return set(getattr(a, "given_flags", None) or ())


def _track_given(actions: list[argparse.Action]) -> None:
    """Make each action note its ``dest`` in ``namespace.given_flags`` when it is used,
    so that ``--scenario`` can tell a flag given as its default from one not given."""
    for action in actions:
        base = type(action)

        class Tracked(base):  # type: ignore[valid-type, misc]
            def __call__(self, parser: Any, namespace: Any, values: Any,
                         option_string: Any = None) -> None:
                given = getattr(namespace, "given_flags", None)
                if given is None:
                    given = set()
                    namespace.given_flags = given
                given.add(self.dest)
                super().__call__(parser, namespace, values, option_string)

        Tracked.__name__ = f"Tracked{base.__name__}"
        action.__class__ = Tracked


def add_arguments(s: argparse.ArgumentParser) -> None:
    """The flags of ``frisch loadgen`` on its subparser ``s``."""
    before = list(s._actions)
    s.add_argument("--scenario", default=None, metavar="NAME",
                   help="run a named preset of issue 12's targets and print each target "
                        "beside the measured figure; flags given override the preset's "
                        "values ('--scenario list' lists them)")
    s.add_argument("--sessions", type=int, default=10, help="sessions to create (10)")
    s.add_argument("--kind", default="bbrf", help="estimator kind (bbrf)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="config value over the kind's example config, JSON where it parses")
    s.add_argument("--rows", type=int, default=1, help="rows per message (1)")
    s.add_argument("--rate", type=float, default=0.0,
                   help="messages/s in total over all publishers (0: as fast as possible)")
    s.add_argument("--duration", type=float, default=5.0, help="publishing seconds (5)")
    s.add_argument("--publishers", type=int, default=1, help="publisher processes (1)")
    s.add_argument("--query-rate", type=float, default=0.0,
                   help="estimate queries per second from a separate process (0: none)")
    s.add_argument("--query-target", choices=("one", "all"), default="one",
                   help="query one session, or every session of the run by wildcard (one)")
    s.add_argument("--query-max-age", type=float, default=0.0, metavar="SECONDS",
                   help="queries accept estimates built up to SECONDS ago (?max_age=; 0: exact)")
    s.add_argument("--query-bundle", action="store_true",
                   help="ask for one reply carrying every matching session (?bundle) instead "
                        "of one reply per session")
    s.add_argument("--query-connect", default=None, metavar="ENDPOINT",
                   help="the query process connects here instead of to the daemon's endpoint "
                        "(a router, a replica, a front process): the path a monitor would "
                        "take; the publishers, watchers and lifecycle queries still use "
                        "--connect or the spawned daemon")
    s.add_argument("--watchers", type=int, default=1,
                   help="subscribers to the estimate publications (1; 0: no update latency)")
    s.add_argument("--baseline", action=argparse.BooleanOptionalAction, default=False,
                   help="also run the same publishers against a count-only zenoh subscriber "
                        "(--no-baseline: not even when the --scenario preset asks for it, "
                        "e.g. for a 10-minute soak)")
    s.add_argument("--spawn-daemon", action="store_true",
                   help="start a frischd on a free loopback port for this run (and stop it)")
    s.add_argument("--publish-interval", type=float, default=None, metavar="SECONDS",
                   help="the spawned daemon's estimate publication period (its default: 0.1)")
    s.add_argument("--daemon-arg", action="append", default=[], metavar="ARG",
                   help="extra frischd argument for --spawn-daemon, repeatable "
                        "(--daemon-arg=--history --daemon-arg=0)")
    s.add_argument("--create-only", action="store_true",
                   help="only create the sessions: creation rate and RSS per session")
    s.add_argument("--create-window", type=int, default=64,
                   help="create/delete queries in flight at once (64)")
    s.add_argument("--max-messages", type=int, default=50_000_000,
                   help="bound on messages published in total (50000000)")
    s.add_argument("--drain-timeout", type=float, default=60.0,
                   help="longest wait for the daemon to account for every row (60)")
    s.add_argument("--drain-idle", type=float, default=10.0,
                   help="give up draining after this many seconds without progress (10)")
    s.add_argument("--final-wait", type=float, default=3.0,
                   help="longest wait for the last estimate publications after the drain (3)")
    s.add_argument("--name-prefix", default=None,
                   help="session names are <name-prefix>/sNNNNN (loadgen/<run id>)")
    s.add_argument("--keep", action="store_true",
                   help="leave the sessions on a running daemon (default: delete them)")
    s.add_argument("--seed", type=int, default=0, help="synthetic data seed (0)")
    s.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    s.set_defaults(given_flags=None)
    _track_given([x for x in s._actions if x not in before])
