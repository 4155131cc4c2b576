"""What every ``frisch`` command shares: the common flags, a client from them, ``--set``."""

from __future__ import annotations

import argparse
import json
from typing import Any

from frisch import wire
from frisch.clients import DEFAULT_ENDPOINT, Client


def common_parser() -> argparse.ArgumentParser:
    """The parent parser of every command that talks to a daemon."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--connect", action=ConnectAction, default=DEFAULT_ENDPOINT,
                        metavar="ENDPOINT",
                        help=f"zenoh endpoint of a daemon or router, repeatable: zenoh tries "
                             f"each ({DEFAULT_ENDPOINT})")
    common.add_argument("--prefix", default=wire.DEFAULT_PREFIX, help="key prefix (frisch)")
    common.add_argument("--timeout", type=float, default=5.0, help="query timeout, seconds")
    common.add_argument("--zenoh-config", metavar="FILE", default="",
                        help="zenoh JSON5 config to start from (credentials, TLS; default: "
                             "$ZENOH_CONFIG); --connect and client mode are applied on top")
    return common


class ConnectAction(argparse.Action):
    """``--connect EP``, repeatable: one flag gives a string (as before), several a list.

    >>> p = argparse.ArgumentParser(); _ = p.add_argument("--connect", action=ConnectAction,
    ...                                                   default="tcp/127.0.0.1:7450")
    >>> p.parse_args([]).connect, p.parse_args(["--connect", "tcp/a:1"]).connect
    ('tcp/127.0.0.1:7450', 'tcp/a:1')
    >>> p.parse_args(["--connect", "tcp/a:1", "--connect", "tcp/b:2"]).connect
    ['tcp/a:1', 'tcp/b:2']
    """

    def __call__(self, parser, namespace, values, option_string=None) -> None:  # noqa: ARG002
        if not getattr(namespace, "_connect_given", False):
            namespace._connect_given = True          # the first flag replaces the default
            setattr(namespace, self.dest, values)
            return
        current = getattr(namespace, self.dest)
        setattr(namespace, self.dest, [*(current if isinstance(current, list) else [current]),
                                       values])


def client_from(args: argparse.Namespace) -> Client:
    """A :class:`~frisch.clients.Client` from the common flags."""
    return Client(args.connect, prefix=args.prefix, timeout=args.timeout,
                  zenoh_config_file=args.zenoh_config or None)


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """``--set key=value``: JSON where it parses (numbers, lists, true), else a string.

    >>> parse_set(["n=3", "noise_cov=[0.3,0.3,0.3]", "method=svd", "exact=true"])
    {'n': 3, 'noise_cov': [0.3, 0.3, 0.3], 'method': 'svd', 'exact': True}
    """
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
