"""End-to-end helpers: real frischd processes and real zenoh sessions on 127.0.0.1.

Multicast scouting is off everywhere; ports are free ports picked per test.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from frisch.clients.client import Client, FrischError

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


class DaemonProcess:
    """A ``frischd`` subprocess; ``stop()`` sends SIGTERM and waits."""

    def __init__(self, *args: str, port: int | None = None, listen: bool = True,
                 daemon_id: str | None = None, log_path: Path | None = None,
                 env: dict[str, str] | None = None) -> None:
        self.port = port if port is not None else (free_port() if listen else None)
        self.id = daemon_id or f"test-{os.getpid()}-{self.port}"
        cmd = [sys.executable, "-m", "frisch.service.main", "--id", self.id, *args]
        if listen:
            cmd += ["--listen", endpoint(self.port)]
        elif "--no-listen" not in args:
            cmd += ["--no-listen"]
        self.cmd = cmd
        self.log_path = log_path
        self._log = open(log_path, "w") if log_path else subprocess.DEVNULL  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=self._log, stderr=self._log,
                                     env={**os.environ, **(env or {})})

    @property
    def endpoint(self) -> str:
        assert self.port is not None
        return endpoint(self.port)

    def wait_ready(self, client: Client, timeout: float = 15.0) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"frischd exited with {self.proc.returncode}: {self.cmd}")
            with contextlib.suppress(FrischError):
                for st in client.request(f"{client.prefix}/@daemon/{self.id}/status",
                                         timeout=1.0):
                    return st
            time.sleep(0.05)
        raise TimeoutError(f"frischd {self.id} did not answer its status within {timeout}s")

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
                raise
        if self._log is not subprocess.DEVNULL:
            self._log.close()
        return self.proc.returncode

    def kill(self) -> None:
        self.stop(signal.SIGKILL)


def connect_client(ep: str, prefix: str = "frisch", timeout: float = 5.0) -> Client:
    """A client-mode zenoh session; retries while the daemon is still binding its port."""
    deadline = time.monotonic() + 15.0
    while True:
        try:
            return Client(ep, prefix=prefix, timeout=timeout)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


@contextlib.contextmanager
def running_daemon(*args: str, tmp_path: Path | None = None, **kw) -> Iterator[
        tuple[DaemonProcess, Client]]:
    """A started daemon and a client connected to it; both closed at exit."""
    log = tmp_path / "frischd.log" if tmp_path else None
    d = DaemonProcess(*args, log_path=log, **kw)
    client = None
    try:
        client = connect_client(d.endpoint)
        d.wait_ready(client)
        yield d, client
    finally:
        if client is not None:
            client.close()
        d.stop()
