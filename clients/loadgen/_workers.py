"""Worker processes of ``frisch loadgen``: start (spawn), handshake, collect, stop.

Every wait is bounded; ``close()`` ends each worker this load generator
started (by its own Process object) if it did not exit by itself.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import time
import traceback
from collections.abc import Callable, Iterator
from multiprocessing.connection import wait as mp_wait
from typing import Any

import zenoh

from frisch.clients import zenoh_config


class WorkerError(RuntimeError):
    pass


@contextlib.contextmanager
def worker_reporting(conn: Any) -> Iterator[list[Any]]:
    """The body of a worker process: a failure goes to the parent as ``("error", trace)``;
    then the zenoh sessions appended to the yielded list are closed, then the pipe."""
    closing: list[Any] = []
    try:
        yield closing
    except Exception:
        with contextlib.suppress(Exception):
            conn.send(("error", traceback.format_exc(limit=6)))
    finally:
        for session in closing:
            session.close()
        conn.close()


def open_session(spec: dict[str, Any]) -> Any:
    """The zenoh session of a worker process: ``spec["endpoint"]`` in ``spec["mode"]``
    (client), from ``spec["zenoh_config"]`` (a zenoh config file) when given."""
    return zenoh.open(zenoh_config(spec["endpoint"], mode=spec.get("mode", "client"),
                                   config_file=spec.get("zenoh_config")))


class Worker:
    def __init__(self, ctx: Any, name: str, target: Callable[..., None], spec: dict[str, Any],
                 progress: Any = None, slot: int = 0) -> None:
        self.name = name
        self.conn, child = ctx.Pipe()
        args: tuple[Any, ...] = (child, spec) if progress is None else (child, spec, progress,
                                                                          slot)
        self.proc = ctx.Process(target=target, args=args, name=name, daemon=True)
        self.proc.start()
        child.close()
        self.info: dict[str, Any] | None = None
        self.result: dict[str, Any] | None = None

    def expect(self, tag: str, timeout: float) -> Any:
        """The next message, which must be ``(tag, ...)``; raises on error or timeout."""
        if not self.conn.poll(timeout):
            raise WorkerError(f"{self.name}: no {tag!r} within {timeout:.0f}s")
        try:
            msg = self.conn.recv()
        except EOFError:
            raise WorkerError(f"{self.name} exited (code {self.proc.exitcode})") from None
        if msg[0] == "error":
            raise WorkerError(f"{self.name} failed:\n{msg[1]}")
        if msg[0] != tag:
            raise WorkerError(f"{self.name}: expected {tag!r}, got {msg[0]!r}")
        return msg

    def send(self, *msg: Any) -> None:
        try:
            self.conn.send(msg)
        except (BrokenPipeError, OSError):
            pass

    def close(self, timeout: float = 10.0) -> None:
        self.send("close")
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(5.0)
        self.conn.close()


class Pool:
    """Workers of one phase, with a shared progress array (one int64 per worker)."""

    def __init__(self, size: int) -> None:
        self.ctx = mp.get_context("spawn")
        self.progress = self.ctx.Array("q", max(size, 1), lock=False)
        self.workers: list[Worker] = []

    def start(self, name: str, target: Callable[..., None], spec: dict[str, Any],
              with_progress: bool = True) -> Worker:
        slot = len(self.workers)
        w = Worker(self.ctx, name, target, spec, self.progress if with_progress else None, slot)
        self.workers.append(w)
        return w

    def ready(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for w in self.workers:
            w.info = w.expect("ready", max(0.1, deadline - time.monotonic()))[1]

    def go(self, t0: float, deadline: float) -> None:
        for w in self.workers:
            w.send("go", t0, deadline)

    def collect(self, workers: list[Worker], timeout: float,
                tick: Callable[[], None] | None = None) -> None:
        """Wait for ``("done", result)`` from each of ``workers``, calling ``tick`` meanwhile."""
        deadline = time.monotonic() + timeout
        pending = [w for w in workers if w.result is None]
        while pending:
            if time.monotonic() > deadline:
                raise WorkerError(f"{pending[0].name}: no result within {timeout:.0f}s")
            for w in list(pending):
                if w.conn.poll(0):
                    w.result = w.expect("done", 1.0)[1]
                    pending.remove(w)
            if pending:
                if tick is not None:
                    tick()
                mp_wait([w.conn for w in pending], timeout=0.25)

    def close(self) -> None:
        for w in self.workers:
            w.close()
        self.workers = []

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
