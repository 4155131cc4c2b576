"""Daemon configuration: an embedded default, a JSON file, command-line flags.

Precedence: defaults < ``--config FILE`` (JSON) < flags. Every key here is
documented in the README ("Daemon configuration").

The config is typed and validated (:meth:`DaemonConfig.validate`), whatever it
came from: a value of the wrong type (``"history": "100"``), a non-integer
count (``history`` 5.5), a non-finite or negative period (``publish_interval``
NaN), ``limits`` that is not a map, an unknown key, or a snapshot path in a
directory that does not exist raises :class:`ConfigError`, whose message
names the key; ``frischd`` prints it and exits with status 2. A list of
strings (``listen``, ``connect``, ``owns``) also accepts one string, taken as
a one-element list (``"owns": "**"`` is ``["**"]``), never split into characters.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
from typing import Any

from frisch import wire

from .batches import STACK


class ConfigError(ValueError):
    """An invalid daemon configuration; the message names the key."""


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    name = {"str": "string", "int": "integer", "float": "number", "list": "list",
            "dict": "map", "NoneType": "null"}.get(type(value).__name__, type(value).__name__)
    return f"{'an' if name[0] in 'aeiou' else 'a'} {name}"


def _check_number(key: str, value: Any, *, integer: bool, minimum: float | None = 0.0,
                  positive: bool = False) -> None:
    """``value`` must be an int (``integer``) or a finite int/float, >= minimum / > 0."""
    what = ("a positive " if positive else "") + ("integer" if integer else "number")
    if integer:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be {'an' if what[0] == 'i' else 'a'} {what}, "
                              f"got {value!r} ({_type_name(value)})")
    else:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a {what}, got {value!r} ({_type_name(value)})")
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite {what}, got {value!r}")
    if positive and value <= 0:
        raise ConfigError(f"{key} must be a {what}, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{key} must be >= {minimum:g}, got {value!r}")


def _integral(value: Any) -> Any:
    """An integral float (``100.0``, as some JSON writers put it) as an int; else as is."""
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    return value


def _check_str(key: str, value: Any) -> None:
    if not isinstance(value, str):
        raise ConfigError(f"{key} must be a string, got {value!r} ({_type_name(value)})")


def _str_list(key: str, value: Any) -> list[str]:
    """A list of strings; one string is a one-element list."""
    if isinstance(value, str):
        return [value]
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{key} must be a list of strings (or one string), got {value!r}")
    return list(value)


LOG_LEVELS = ("debug", "info", "warn", "error")
# not zenohd's 7447: a zenoh router and a frischd with defaults can share a host (issue 13)
DEFAULT_LISTEN = "tcp/127.0.0.1:7450"
ZENOH_CONFIG_ENV = "ZENOH_CONFIG"   # a zenoh config file, when zenoh_config_file is not set


@dataclasses.dataclass
class Limits:
    """Safe defaults; exceeding one is a clear error, never an out-of-memory."""

    max_sessions: int = 100_000
    max_rows_per_message: int = 100_000
    max_payload_bytes: int = 16 * 1024 * 1024
    max_width: int = 256          # columns per row (n, or inputs+outputs)
    max_order: int = 64           # na, nb, n_zeta, l, m/n-type order parameters
    max_window: int = 1_000_000   # bbrf window length m
    max_publishers_per_session: int = 64
    max_publish_rate: float = 50.0  # estimate publications per second per session
    max_history: int = 10_000
    max_config_int: int = 1_000_000        # any integer anywhere in a session config
    max_window_cells: int = 10_000_000     # window length m times row width n
    max_state_bytes: int = 64 * 1024 * 1024          # one session's estimator state
    max_total_state_bytes: int = 2 * 1024 * 1024 * 1024  # all sessions together
    max_pending_bytes: int = 32 * 1024 * 1024     # sample payloads taken into one worker pass
    max_channel_messages: int = 8192   # samples waiting in zenoh's channel for the worker

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            integer = isinstance(f.default, int)
            value = _integral(value) if integer else value
            setattr(self, f.name, value)
            _check_number(f"limits.{f.name}", value, integer=integer, positive=True)

    def set_from_text(self, key: str, text: str) -> None:
        """``--limit NAME=VALUE``: a known limit, a number of the limit's type."""
        fields = {f.name: f for f in dataclasses.fields(self)}
        field = fields.get(key)
        if field is None:
            raise ConfigError(f"--limit expects NAME=VALUE with a known limit name, got "
                              f"{key!r} (known: {', '.join(sorted(fields))})")
        try:
            value: float = float(text)
        except ValueError:
            raise ConfigError(f"--limit {key}: not a number: {text!r}") from None
        if not math.isfinite(value) or value <= 0:
            raise ConfigError(f"--limit {key}: must be a positive finite number, got {text!r}")
        if isinstance(field.default, int):
            if not value.is_integer():
                raise ConfigError(f"--limit {key}: must be an integer, got {text!r}")
            value = int(value)
        setattr(self, key, value)


@dataclasses.dataclass
class DaemonConfig:
    mode: str = "peer"
    listen: list[str] = dataclasses.field(default_factory=lambda: [DEFAULT_LISTEN])
    connect: list[str] = dataclasses.field(default_factory=list)
    prefix: str = wire.DEFAULT_PREFIX
    id: str = ""
    owns: list[str] = dataclasses.field(default_factory=lambda: ["**"])
    publish_interval: float = 0.1   # seconds between estimate publications of a session
    history: int = 100              # estimates kept per session for `?history=N`
    snapshot: str = ""              # file; empty = no snapshots
    snapshot_interval: float = 30.0  # seconds between periodic snapshots; 0 = only on stop
    metrics: str = ""               # host:port of the Prometheus text endpoint; empty = off
    metrics_estimates: str = ""     # key expression (relative to prefix): estimates as gauges
    metrics_estimates_limit: int = 10_000   # frisch_estimate series per scrape, at most
    log_level: str = "info"
    zenoh: dict[str, Any] = dataclasses.field(default_factory=dict)  # passthrough JSON5 keys
    zenoh_config_file: str = ""
    multicast_scouting: bool = False
    demo: bool = False
    switch_interval: float = 0.0005  # seconds: CPython GIL switch interval (default 0.005)
    stacked_updates: int = STACK    # sessions updated together (Estimator.update_many); 1: alone
    inline_queries: bool = True     # @estimate queries answered by the loops at their pauses
    malloc_trim_interval: float = 10.0  # seconds between glibc malloc_trim(0) calls; 0: off
    limits: Limits = dataclasses.field(default_factory=Limits)

    def validate(self) -> None:
        self._check_types()
        if self.mode not in ("peer", "router", "client"):
            raise ConfigError(f"mode must be peer, router or client, got {self.mode!r}")
        if not self.prefix or any(c in self.prefix for c in "*$?#@") or self.prefix.endswith("/"):
            raise ConfigError(f"invalid prefix {self.prefix!r}")
        if self.log_level not in LOG_LEVELS:
            raise ConfigError(f"log_level must be one of {', '.join(LOG_LEVELS)}, "
                              f"got {self.log_level!r}")
        self.limits.validate()
        if not 0 <= self.history <= self.limits.max_history:
            raise ConfigError(f"history must be in [0, {self.limits.max_history}] "
                              f"(limits.max_history), got {self.history!r}")
        if not self.id:
            self.id = f"{socket.gethostname()}-{os.getpid()}"
        for chunk in self.id.split("/"):
            if not chunk or any(c in chunk for c in "*$?#@"):
                raise ConfigError(f"invalid daemon id {self.id!r}")
        if not self.owns:
            raise ConfigError("owns must list at least one key expression")
        for ke in self.owns:
            if not ke or ke.startswith("/") or ke.endswith("/") or "@" in ke:
                raise ConfigError(f"invalid owns key expression {ke!r} (relative to the prefix, "
                                 "e.g. 'plant-a/**')")
        if not 0 <= self.switch_interval <= 1:
            raise ConfigError("switch_interval must be in [0, 1] seconds (0: leave CPython's)")
        if not 1 <= self.stacked_updates <= 1024:
            raise ConfigError("stacked_updates must be in [1, 1024] sessions (1: one at a time)")
        if self.metrics:
            host, sep, port = self.metrics.rpartition(":")
            if not sep or not host or not port.isdigit():
                raise ConfigError(f"metrics must be HOST:PORT, got {self.metrics!r}")
        ke = self.metrics_estimates
        if ke:
            if ke.startswith("/") or ke.endswith("/") or "@" in ke:
                raise ConfigError(f"metrics_estimates: invalid key expression {ke!r} (relative "
                                  "to the prefix, e.g. 'plant-a/**')")
            try:
                import zenoh

                zenoh.KeyExpr(f"{self.prefix}/{ke}")
            except Exception as exc:
                raise ConfigError(f"metrics_estimates: invalid key expression {ke!r}: "
                                  f"{exc}") from None
        for key, value in self.zenoh.items():
            check_zenoh_value(key, value)

    def check_paths(self) -> None:
        """Files the daemon will write, checked on this host before it starts.

        Apart from :meth:`validate` so that a config meant for another host (a
        container's ``/data``) can be validated here.
        """
        if self.snapshot:
            path = os.path.abspath(self.snapshot)
            directory = os.path.dirname(path)
            if os.path.isdir(path):
                raise ConfigError(f"snapshot {self.snapshot!r} is a directory, not a file")
            if not os.path.isdir(directory):
                raise ConfigError(f"snapshot {self.snapshot!r}: directory {directory!r} "
                                  "does not exist")
            if not os.access(directory, os.W_OK | os.X_OK):
                raise ConfigError(f"snapshot {self.snapshot!r}: directory {directory!r} "
                                  "is not writable")

    def _check_types(self) -> None:
        """Every key has its type (``ConfigError`` naming the key); normalises lists."""
        for key in ("mode", "prefix", "id", "snapshot", "metrics", "log_level",
                    "zenoh_config_file", "metrics_estimates"):
            _check_str(key, getattr(self, key))
        for key in ("listen", "connect", "owns"):
            setattr(self, key, _str_list(key, getattr(self, key)))
        for key in ("publish_interval", "snapshot_interval", "switch_interval",
                    "malloc_trim_interval"):
            _check_number(key, getattr(self, key), integer=False)
        self.history = _integral(self.history)
        _check_number("history", self.history, integer=True)
        self.stacked_updates = _integral(self.stacked_updates)
        _check_number("stacked_updates", self.stacked_updates, integer=True)
        self.metrics_estimates_limit = _integral(self.metrics_estimates_limit)
        _check_number("metrics_estimates_limit", self.metrics_estimates_limit, integer=True,
                      positive=True)
        for key in ("multicast_scouting", "demo", "inline_queries"):
            if not isinstance(getattr(self, key), bool):
                raise ConfigError(f"{key} must be true or false, got {getattr(self, key)!r}")
        if not isinstance(self.zenoh, dict) or not all(isinstance(k, str) for k in self.zenoh):
            raise ConfigError(f"zenoh must be a map of zenoh config keys, got {self.zenoh!r}")
        if not isinstance(self.limits, Limits):
            raise ConfigError(f"limits must be a map, got {self.limits!r}")

    @classmethod
    def from_dict(cls, values: Any) -> DaemonConfig:
        """A config from a JSON object, type-checked (``ConfigError`` naming the key)."""
        if not isinstance(values, dict):
            raise ConfigError(f"the config must be a JSON object, got {_type_name(values)}")
        values = dict(values)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = {str(k) for k in values} - known
        if unknown:
            raise ConfigError(f"unknown config keys: {', '.join(sorted(unknown))} "
                              f"(known: {', '.join(sorted(known))})")
        limits = values.pop("limits", None)
        if limits is None:
            limits = {}
        if not isinstance(limits, dict):
            raise ConfigError(f"limits must be a map of limit names to numbers, got {limits!r}")
        lknown = {f.name for f in dataclasses.fields(Limits)}
        if {str(k) for k in limits} - lknown:
            raise ConfigError(f"unknown limits: {', '.join(sorted(set(limits) - lknown))}")
        cfg = cls(**values, limits=Limits(**limits))
        cfg._check_types()           # the rest (ranges, paths) once flags are applied
        cfg.limits.validate()
        return cfg

    @classmethod
    def load(cls, path: str) -> DaemonConfig:
        try:
            with open(path, encoding="utf-8") as fh:
                doc = json.load(fh)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}: not valid JSON: {exc}") from None
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
        try:
            return cls.from_dict(doc)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def zenoh_config(self):
        """The zenoh.Config this daemon opens its session with."""
        import zenoh

        path = self.zenoh_config_path()
        conf = zenoh.Config.from_file(path) if path else zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(self.connect))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        # zenoh drops (silently, keeping the link) any message larger than this, so a
        # giant payload never reaches Python; slack so that max_payload_bytes+1 still
        # arrives and gets a clear too_large error.
        conf.insert_json5("transport/link/rx/max_message_size",
                          json.dumps(int(self.limits.max_payload_bytes) + 65536))
        for key, value in self.zenoh.items():
            conf.insert_json5(key, zenoh_json5(value))
        return conf

    def zenoh_config_path(self) -> str:
        """``zenoh_config_file``, else the ``ZENOH_CONFIG`` environment variable, else ''."""
        return self.zenoh_config_file or os.environ.get(ZENOH_CONFIG_ENV, "")


class RawJSON5(str):
    """A ``zenoh`` value given as JSON5 text (``--zenoh KEY=VALUE``), handed to zenoh as is."""


def zenoh_json5(value: Any) -> str:
    """The JSON5 text zenoh's ``Config.insert_json5`` gets for a passthrough value."""
    return str(value) if isinstance(value, RawJSON5) else json.dumps(value)


def check_zenoh_value(key: str, value: Any) -> None:
    """``ConfigError`` naming ``zenoh.KEY`` unless zenoh accepts the value for the key.

    zenoh itself parses the JSON5 and checks the key against its schema, on a
    scratch config, so a bad value is refused at start with a clear message.
    """
    import zenoh

    try:
        zenoh.Config().insert_json5(key, zenoh_json5(value))
    except Exception as exc:
        raise ConfigError(f"zenoh.{key}: zenoh refused {str(value)!r}: "
                          f"{zenoh_error_text(exc)}") from None


def zenoh_error_text(exc: Exception) -> str:
    """zenoh's error message without the Rust source location."""
    text = str(exc)
    cut = text.find(" at /")
    return text[:cut] if cut > 0 else text


def parse_zenoh_item(item: str) -> tuple[str, Any]:
    """``--zenoh KEY=VALUE``: VALUE is JSON5 as zenoh parses it; a bare word is a string.

    zenoh parses the value (``Config.insert_json5``), so every JSON5 form works
    (``{enabled: false}``, ``'a'``, trailing commas, comments). A value that is
    not JSON5 but that zenoh accepts as a string (``user=alice``) is that
    string, as before. Anything else is a ``ConfigError`` naming the key.

    >>> parse_zenoh_item("transport/link/tx/lease=5000")
    ('transport/link/tx/lease', '5000')
    >>> parse_zenoh_item("transport/auth/usrpwd/user=alice")
    ('transport/auth/usrpwd/user', 'alice')
    """
    import zenoh

    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--zenoh expects KEY=VALUE (VALUE in JSON5), got {item!r}")
    try:
        zenoh.Config().insert_json5(key, text)
        return key, RawJSON5(text)
    except Exception as exc:
        first = exc
    try:
        zenoh.Config().insert_json5(key, json.dumps(text))
        return key, text
    except Exception:
        pass
    raise ConfigError(f"--zenoh {key}: zenoh refused {text!r}: {zenoh_error_text(first)}")
