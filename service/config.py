"""Daemon configuration: an embedded default, a JSON file, command-line flags.

Precedence: defaults < ``--config FILE`` (JSON) < flags. Every key here is
documented in the README ("Daemon configuration").
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
from typing import Any

from frisch import wire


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
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                raise ValueError(f"limits.{f.name} must be a positive number, got {value!r}")


@dataclasses.dataclass
class DaemonConfig:
    mode: str = "peer"
    listen: list[str] = dataclasses.field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = dataclasses.field(default_factory=list)
    prefix: str = wire.DEFAULT_PREFIX
    id: str = ""
    owns: list[str] = dataclasses.field(default_factory=lambda: ["**"])
    publish_interval: float = 0.1   # seconds between estimate publications of a session
    history: int = 100              # estimates kept per session for `?history=N`
    snapshot: str = ""              # file; empty = no snapshots
    snapshot_interval: float = 30.0  # seconds between periodic snapshots; 0 = only on stop
    metrics: str = ""               # host:port of the Prometheus text endpoint; empty = off
    log_level: str = "info"
    zenoh: dict[str, Any] = dataclasses.field(default_factory=dict)  # passthrough JSON5 keys
    zenoh_config_file: str = ""
    multicast_scouting: bool = False
    demo: bool = False
    switch_interval: float = 0.0005  # seconds: CPython GIL switch interval (default 0.005)
    limits: Limits = dataclasses.field(default_factory=Limits)

    def validate(self) -> None:
        if self.mode not in ("peer", "router", "client"):
            raise ValueError(f"mode must be peer, router or client, got {self.mode!r}")
        if not self.prefix or any(c in self.prefix for c in "*$?#@") or self.prefix.endswith("/"):
            raise ValueError(f"invalid prefix {self.prefix!r}")
        if self.publish_interval < 0:
            raise ValueError("publish_interval must be >= 0")
        if not 0 <= self.history <= self.limits.max_history:
            raise ValueError(f"history must be in [0, {self.limits.max_history}]")
        if not self.id:
            self.id = f"{socket.gethostname()}-{os.getpid()}"
        for chunk in self.id.split("/"):
            if not chunk or any(c in chunk for c in "*$?#@"):
                raise ValueError(f"invalid daemon id {self.id!r}")
        if not self.owns:
            raise ValueError("owns must list at least one key expression")
        for ke in self.owns:
            if not ke or ke.startswith("/") or ke.endswith("/") or "@" in ke:
                raise ValueError(f"invalid owns key expression {ke!r} (relative to the prefix, "
                                 "e.g. 'plant-a/**')")
        if not 0 <= self.switch_interval <= 1:
            raise ValueError("switch_interval must be in [0, 1] seconds (0: leave CPython's)")
        if self.snapshot_interval < 0:
            raise ValueError("snapshot_interval must be >= 0")
        if self.metrics:
            host, sep, port = self.metrics.rpartition(":")
            if not sep or not host or not port.isdigit():
                raise ValueError(f"metrics must be HOST:PORT, got {self.metrics!r}")
        self.limits.validate()

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DaemonConfig:
        values = dict(values)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown config keys: {', '.join(sorted(unknown))}")
        limits = values.pop("limits", {}) or {}
        lknown = {f.name for f in dataclasses.fields(Limits)}
        if set(limits) - lknown:
            raise ValueError(f"unknown limits: {', '.join(sorted(set(limits) - lknown))}")
        cfg = cls(**values, limits=Limits(**limits))
        return cfg

    @classmethod
    def load(cls, path: str) -> DaemonConfig:
        with open(path, encoding="utf-8") as fh:
            return cls.from_dict(json.load(fh))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def zenoh_config(self):
        """The zenoh.Config this daemon opens its session with."""
        import zenoh

        conf = zenoh.Config.from_file(self.zenoh_config_file) if self.zenoh_config_file \
            else zenoh.Config()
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
            conf.insert_json5(key, json.dumps(value))
        return conf
