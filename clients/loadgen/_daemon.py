"""The daemon under test: spawned by ``--spawn-daemon`` or found through its status.

A spawned daemon is the installed ``frischd`` program (a subprocess on a free
loopback port, multicast scouting off); clients never import ``service``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from frisch import wire
from frisch.clients import Client, FrischError

from ._stats import ProcProbe


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def frischd_command() -> list[str]:
    """``frischd`` next to this interpreter (a venv), else on PATH."""
    here = Path(sys.executable).parent / "frischd"
    if here.exists():
        return [str(here)]
    found = shutil.which("frischd")
    if found:
        return [found]
    raise FileNotFoundError("frischd is not installed next to this Python nor on PATH")


class SpawnedDaemon:
    """``frischd`` on ``tcp/127.0.0.1:<free port>``; ``stop()`` sends SIGTERM and waits."""

    def __init__(self, *, prefix: str, publish_interval: float | None,
                 extra_args: list[str] | None = None, command: list[str] | None = None) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.id = f"loadgen-{os.getpid()}-{self.port}"
        self.prefix = prefix
        cmd = [*(command or frischd_command()), "--id", self.id, "--listen", self.endpoint,
               "--prefix", prefix, "--log-level", "warn"]
        if publish_interval is not None:
            cmd += ["--publish-interval", str(publish_interval)]
        cmd += list(extra_args or [])
        self.cmd = cmd
        self._logfile = tempfile.NamedTemporaryFile(  # noqa: SIM115
            prefix="frischd-loadgen-", suffix=".log", delete=False)
        self.log_path = self._logfile.name
        self.proc = subprocess.Popen(cmd, stdout=self._logfile, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)
        self.pid = self.proc.pid

    def connect(self, timeout: float, wait: float = 60.0) -> Client:
        """A client session, retried while the daemon is still starting (bounded)."""
        deadline = time.monotonic() + wait
        while True:
            try:
                return Client(self.endpoint, prefix=self.prefix, timeout=timeout)
            except Exception:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"frischd exited with {self.proc.returncode}; "
                                       f"log: {self.log_tail()}") from None
                if time.monotonic() > deadline:
                    raise TimeoutError(f"spawned frischd did not listen within {wait:.0f}s; "
                                       f"log: {self.log_tail()}") from None
                time.sleep(0.1)

    def wait_ready(self, client: Client, timeout: float = 30.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"frischd exited with {self.proc.returncode}; "
                                   f"log: {self.log_tail()}")
            with contextlib.suppress(FrischError):
                for st in client.request(wire.daemon_key(self.prefix, self.id, "status"),
                                         timeout=1.0):
                    return st
            time.sleep(0.05)
        raise TimeoutError(f"spawned frischd did not answer within {timeout}s; "
                           f"log: {self.log_tail()}")

    def log_tail(self, n: int = 2000) -> str:
        try:
            return Path(self.log_path).read_text(errors="replace")[-n:]
        except OSError:
            return ""

    def stop(self, timeout: float = 10.0) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._logfile.close()
        with contextlib.suppress(OSError):
            os.unlink(self.log_path)
        return self.proc.returncode


def connect(endpoint: str, prefix: str, timeout: float, wait: float = 15.0,
            config_file: str | None = None) -> Client:
    """A client session; retries while a daemon is still binding its port."""
    deadline = time.monotonic() + wait
    while True:
        try:
            return Client(endpoint, prefix=prefix, timeout=timeout,
                          zenoh_config_file=config_file)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def find_pid(status: dict[str, Any]) -> tuple[int | None, str]:
    """PID of a daemon from its status reply, when it runs on this machine.

    Uses ``status["pid"]`` when the daemon reports one; otherwise the default
    id ``<hostname>-<pid>``, accepted only when the host name matches and
    that process runs frischd. Returns ``(pid or None, how / why not)``.
    """
    pid = status.get("pid")
    host = status.get("host") or status.get("hostname")
    if isinstance(pid, int) and (host is None or host == socket.gethostname()):
        if ProcProbe(pid).available():
            return pid, "status.pid"
        return None, f"status reports pid {pid}, which does not run on this machine"
    ident = str(status.get("id", ""))
    head, sep, tail = ident.rpartition("-")
    if sep and tail.isdigit() and head == socket.gethostname():
        probe = ProcProbe(int(tail))
        cmd = probe.cmdline()
        if probe.available() and ("frischd" in cmd or "frisch.service.main" in cmd):
            return int(tail), "daemon id <hostname>-<pid>"
    return None, "the daemon's status has no pid (spawn it with --spawn-daemon to measure it)"
