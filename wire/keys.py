"""Key space.

Everything lives under a prefix (default ``frisch``). A session name is one or
more chunks (``plant-a/line-1/flow``); channels are verbatim ``@`` chunks after
the name, so a name never collides with a channel and ``**`` never matches a
channel by accident::

    <prefix>/<name>/@samples    put: sample batches
    <prefix>/<name>/@estimate   queryable + publication: current estimate
    <prefix>/<name>/@create     queryable: create (payload: kind + config)
    <prefix>/<name>/@delete     queryable
    <prefix>/<name>/@reset      queryable
    <prefix>/<name>/@config     queryable: kind + normalised config
    <prefix>/<name>/@stats      queryable: stream counters only (cheap)
    <prefix>/@daemon/<id>/status   queryable: per-daemon counters
    <prefix>/@daemon/<id>/alive    liveliness token
"""

from __future__ import annotations

import re

DEFAULT_PREFIX = "frisch"
CHANNELS = ("samples", "estimate", "create", "delete", "reset", "config", "stats")

_CHUNK = re.compile(r"^[A-Za-z0-9_.:=+,-]+$")
MAX_NAME_LENGTH = 256


def check_name(name: str) -> str:
    """A session name: '/'-separated chunks of [A-Za-z0-9_.:=+,-], no wildcards, no '@'."""
    if not isinstance(name, str) or not name:
        raise ValueError("session name must be a non-empty string")
    if len(name) > MAX_NAME_LENGTH:
        raise ValueError(f"session name longer than {MAX_NAME_LENGTH} characters")
    for chunk in name.split("/"):
        if not _CHUNK.match(chunk):
            raise ValueError(
                f"invalid session name {name!r}: chunks may hold letters, digits and _.:=+,- "
                "(no '*', '$', '@', '?', '#', empty chunks)"
            )
    return name


def channel_key(prefix: str, name: str, channel: str) -> str:
    """``<prefix>/<name>/@<channel>``; ``name`` may be a key expression (``a/**``)."""
    return f"{prefix}/{name}/@{channel}"


def split_channel_key(prefix: str, key: str) -> tuple[str, str] | None:
    """Inverse of :func:`channel_key` for a concrete key: ``(name, channel)`` or None."""
    head = prefix + "/"
    if not key.startswith(head):
        return None
    rest = key[len(head):]
    name, sep, channel = rest.rpartition("/@")
    if not sep or not name or "/" in channel or "@" in name:
        return None
    return name, channel


def daemon_key(prefix: str, daemon_id: str, what: str = "status") -> str:
    return f"{prefix}/@daemon/{daemon_id}/{what}"
