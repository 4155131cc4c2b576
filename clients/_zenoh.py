"""The zenoh configuration every client opens its session with.

One builder for the Python client, the CLI, the plots, and each process of
the load generator (publishers, querier, watchers, the baseline sink).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import Any

import zenoh

# frischd's default listen endpoint: not zenohd's 7447, so a router and a daemon
# with defaults can share a host (issue 13)
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7450"
ZENOH_CONFIG_ENV = "ZENOH_CONFIG"


def zenoh_config(connect: str | Sequence[str] | None = None, *, mode: str = "client",
                 listen: Sequence[str] | None = None, extra: dict[str, Any] | None = None,
                 config_file: str | None = None) -> zenoh.Config:
    """A ``zenoh.Config`` for a client node.

    ``connect``: one endpoint or a list of them (default
    :data:`DEFAULT_ENDPOINT`, unless the node ``listen``\\ s: then none).
    Multicast scouting is off. A node in ``peer`` or ``router`` mode listens
    on ``listen`` only (no endpoint when not given), never on every interface.
    ``extra`` entries are set last (``{"transport/auth/usrpwd/user": "ops"}``),
    over ``config_file`` (a zenoh JSON5 file to start from: TLS, credentials;
    default: the file named by the ``ZENOH_CONFIG`` environment variable, as
    zenoh's own tools do).

    >>> conf = zenoh_config(["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"])
    >>> json.loads(conf.get_json("connect/endpoints"))
    ['tcp/10.0.0.1:7447', 'tcp/10.0.0.2:7447']
    >>> json.loads(zenoh_config().get_json("mode"))
    'client'
    """
    config_file = config_file or os.environ.get(ZENOH_CONFIG_ENV) or None
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    if isinstance(connect, str):
        endpoints = [connect]
    elif connect:
        endpoints = list(connect)
    else:
        endpoints = [] if listen else [DEFAULT_ENDPOINT]
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps(endpoints))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    elif mode != "client":
        conf.insert_json5("listen/endpoints", "[]")
    for key, value in (extra or {}).items():
        conf.insert_json5(key, json.dumps(value))
    return conf
