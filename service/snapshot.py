"""Snapshots: every session's config, exact estimator state and stream positions.

A snapshot file is written atomically (write a temporary file next to it,
fsync, rename over the old one, fsync the directory), so a crash at any moment
leaves either the previous snapshot or the new one, never a mix. Layout::

    b"FRISCHSNAP\\n" | u64 little-endian payload length | u32 crc32 | payload

where payload is a ``wire`` msgpack map ``{magic, format, daemon, prefix, owns,
time, sessions: [record...]}``. A record holds the session name, kind, the
estimator's ``state()`` (itself wire-encoded, numpy arrays exact), the stream
counters, every publisher's next expected row (``seq``) in LRU order, the
error counts and the version. The state is encoded under the session lock, so
state and publisher positions always belong to the same instant: after a crash
the first message of a known publisher reports as ``missing`` exactly the rows
acknowledged after the snapshot.

Records this daemon cannot restore (a name it no longer owns, a kind that is
not installed, a limit) are *carried*: kept verbatim and written into every
later snapshot, so a configuration change never silently deletes data.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import struct
import threading
import time
import zlib
from typing import TYPE_CHECKING, Any

from frisch import estimators, wire

from . import logs
from .config import DaemonConfig
from .errors import DaemonError
from .limits import check_config
from .registry import Registry

if TYPE_CHECKING:
    import zenoh

    from .session import Session

HEADER = b"FRISCHSNAP\n"
MAGIC = "frisch-snapshot"
FORMAT = 1
_LEN = struct.Struct("<QI")


class SnapshotError(Exception):
    """A snapshot file that cannot be read (corrupt, truncated, wrong format)."""


class SnapshotLocked(SnapshotError):
    """Another daemon holds the snapshot path (its lock file is locked)."""


def lock_path(path: str) -> str:
    """The lock file of a snapshot path: ``<path>.lock`` next to it."""
    return f"{path}.lock"


class PathLock:
    """An exclusive ``fcntl.flock`` on ``<path>.lock``, held while a daemon runs.

    The kernel releases it when the process dies (even by ``kill -9``), so a
    crash never leaves a stale lock. The file itself stays (it holds the pid
    of the last holder); removing it would race with a daemon starting.
    """

    def __init__(self, path: str) -> None:
        self.path = lock_path(path)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> None:
        """Take the lock, or raise :class:`SnapshotLocked` naming the holder's pid."""
        if self._fd is not None:
            return
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = ""
            with contextlib.suppress(OSError):
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip()
            os.close(fd)
            raise SnapshotLocked(
                f"snapshot {self.path[:-5]!r} is in use by another daemon"
                f"{f' (pid {holder})' if holder else ''}: lock file {self.path!r} is locked; "
                "give each daemon its own --snapshot path") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            with contextlib.suppress(OSError):
                fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


# ------------------------------------------------------------------ records
def session_record(sess: Session) -> dict[str, Any]:
    """One session, consistent: everything is copied under the session lock."""
    with sess.lock:
        state = wire.encode(sess.estimator.state())
        return {
            "name": sess.name, "kind": sess.kind, "state": state,
            "stream": dict(sess.stream), "publishers": [[p, int(pos)] for p, pos in
                                                       sess.publishers.items()],
            "errors": dict(sess.errors), "version": int(sess.version),
            "created": sess.created, "last_update": sess.last_update,
            "samples": int(sess.estimator.samples),
            "source": sess.source,       # sessions fed from an existing key (sources.py)
        }


def apply_record(sess: Session, rec: dict[str, Any]) -> None:
    """Stream counters and publisher positions of ``rec`` onto a fresh session."""
    with sess.lock:
        for key, value in (rec.get("stream") or {}).items():
            if key in sess.stream and isinstance(value, int):
                sess.stream[key] = value
        sess.publishers.clear()
        for pub, pos in rec.get("publishers") or []:
            sess.publishers[str(pub)] = int(pos)
        sess.errors = {str(k): int(v) for k, v in (rec.get("errors") or {}).items()}
        sess.version = int(rec.get("version", 0))
        sess.published_version = -1          # publish the restored estimate once
        sess.created = float(rec.get("created", sess.created))
        sess.last_update = float(rec.get("last_update", 0.0))
        sess.changed()


def _valid_name(name: str) -> bool:
    try:
        wire.check_name(name)
    except ValueError:
        return False
    return True


def check_restorable(est: estimators.Estimator, reg: Registry) -> None:
    """The limits of a create, for a restored estimator (``DaemonError`` with its code)."""
    check_config(est.config.to_dict(), reg.limits)
    if est.width > reg.limits.max_width:
        raise DaemonError("limit_exceeded",
                          f"row width {est.width} exceeds max_width {reg.limits.max_width}")


# -------------------------------------------------------------------- files
def encode_file(doc: dict[str, Any]) -> bytes:
    payload = wire.encode(doc)
    return HEADER + _LEN.pack(len(payload), zlib.crc32(payload)) + payload


def decode_file(data: bytes) -> dict[str, Any]:
    if not data.startswith(HEADER):
        raise SnapshotError("not a frisch snapshot (bad header)")
    head = len(HEADER) + _LEN.size
    if len(data) < head:
        raise SnapshotError("truncated snapshot header")
    size, crc = _LEN.unpack_from(data, len(HEADER))
    payload = data[head:]
    if len(payload) != size:
        raise SnapshotError(f"truncated snapshot: {len(payload)} of {size} payload bytes")
    if zlib.crc32(payload) != crc:
        raise SnapshotError("snapshot checksum mismatch")
    try:
        doc = wire.decode(payload)
    except wire.WireError as exc:
        raise SnapshotError(f"undecodable snapshot: {exc}") from None
    if not isinstance(doc, dict) or doc.get("magic") != MAGIC:
        raise SnapshotError("not a frisch snapshot (bad magic)")
    if doc.get("format") != FORMAT:
        raise SnapshotError(f"unsupported snapshot format {doc.get('format')!r}")
    return doc


def read_snapshot(path: str) -> dict[str, Any]:
    with open(path, "rb") as fh:
        return decode_file(fh.read())


def record_state(rec: dict[str, Any]) -> dict[str, Any]:
    """The estimator ``state()`` stored in a record (arrays exact)."""
    return wire.decode(rec["state"])


def write_atomic(path: str, data: bytes) -> None:
    """Write, fsync, rename, fsync the directory. Mode 0600 (state is data)."""
    directory = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(directory, f".{os.path.basename(path)}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        try:
            view = memoryview(data)
            while view:
                n = os.write(fd, view)
                view = view[n:]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        # a failed write (disk full, I/O error) leaves no temporary file behind
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    dfd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


# --------------------------------------------------------------- snapshotter
class Snapshotter:
    """Snapshots of ``registry`` in the file ``config.snapshot``.

    The daemon calls :meth:`restore` before zenoh opens, :meth:`start` (the
    ``@daemon/<id>/snapshot`` queryable and the periodic timer) once it
    serves, :meth:`stop` first when it stops, and :meth:`write` ("stop") last.
    """

    def __init__(self, registry: Registry, config: DaemonConfig) -> None:
        self.registry = registry
        self.path = config.snapshot
        self.interval = config.snapshot_interval
        self.daemon_id = config.id
        self.prefix = config.prefix
        self.owns = list(config.owns)
        self.carried: list[dict[str, Any]] = []
        self.count = 0
        self.failures = 0
        self.last: dict[str, Any] = {}
        self.restored: dict[str, Any] = {}
        self.last_error = ""
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._queryable: zenoh.Queryable | None = None
        self._lock = PathLock(self.path)

    # ------------------------------------------------------------------- lock
    def lock(self) -> None:
        """Hold the snapshot path (``<path>.lock``); :class:`SnapshotLocked` if another has it."""
        self._lock.acquire()

    def unlock(self) -> None:
        self._lock.release()

    # ---------------------------------------------------------------- restore
    def restore(self) -> dict[str, Any]:
        """Load the snapshot file into the daemon (before zenoh starts).

        A missing file is a fresh start; an unreadable one raises
        :class:`SnapshotError` (the daemon refuses to start rather than
        overwrite data with an empty snapshot).
        """
        t0 = time.perf_counter()
        if not os.path.exists(self.path):
            self.restored = {"sessions": 0, "carried": 0, "seconds": 0.0, "file": False}
            logs.log("snapshot_none", path=self.path)
            return self.restored
        doc = read_snapshot(self.path)
        reg = self.registry
        restored = 0
        carried: list[dict[str, Any]] = []
        reasons: dict[str, str] = {}
        # records carried by an earlier daemon get another chance here
        for rec in [*(doc.get("sessions") or []), *(doc.get("carried") or [])]:
            name = rec.get("name") if isinstance(rec, dict) else None
            why = None
            if not isinstance(rec, dict) or not isinstance(name, str):
                why = "bad_record"
            elif not _valid_name(name):
                why = "bad_name"           # the checks of create: never a live ctl/* session
            elif not reg.owns(name):
                why = "not_owned"
            elif name in reg:
                why = "duplicate"
            else:
                try:
                    state = record_state(rec)
                    est = estimators.from_state(state)
                    check_restorable(est, reg)
                    sess = reg.insert(name, est, source=rec.get("source"))
                    apply_record(sess, rec)
                    restored += 1
                except Exception as exc:
                    why = getattr(exc, "code", None) or type(exc).__name__
                    logs.log("snapshot_restore_failed", "error", session=name, code=why,
                             message=str(exc))
            if why is not None:
                carried.append(rec)
                if len(reasons) < 100:
                    reasons[str(name)] = why
                logs.log("snapshot_carried", "warn", session=name, code=why)
        self.carried = carried
        self.restored = {"sessions": restored, "carried": len(carried),
                         "seconds": time.perf_counter() - t0, "file": True,
                         "time": doc.get("time"), "daemon": doc.get("daemon"),
                         "carried_reasons": reasons}
        logs.log("snapshot_restored", path=self.path, sessions=restored, carried=len(carried),
                 seconds=f"{self.restored['seconds']:.4f}", written_by=doc.get("daemon"))
        return self.restored

    # ------------------------------------------------------------------ write
    def write(self, reason: str = "manual") -> dict[str, Any]:
        """Snapshot every session now; returns ``{path, sessions, bytes, seconds, time}``."""
        with self._write_lock:
            t0 = time.perf_counter()
            try:
                records = [session_record(s) for s in self.registry.sessions()]
                live = {r["name"] for r in records}
                # a session created since under a carried name replaces the old record
                self.carried = [r for r in self.carried
                                if not (isinstance(r, dict) and r.get("name") in live)]
                doc = {"magic": MAGIC, "format": FORMAT, "daemon": self.daemon_id,
                       "prefix": self.prefix, "owns": list(self.owns), "time": time.time(),
                       "sessions": records, "carried": self.carried}
                data = encode_file(doc)
                write_atomic(self.path, data)
            except Exception as exc:
                self.failures += 1
                self.last_error = repr(exc)
                logs.log("snapshot_failed", "error", path=self.path, code="snapshot_failed",
                         reason=reason, message=repr(exc))
                raise
            self.count += 1
            self.last = {"path": self.path, "sessions": len(records), "bytes": len(data),
                         "seconds": time.perf_counter() - t0, "time": doc["time"],
                         "reason": reason,
                         "samples": {r["name"]: r["samples"] for r in records}}
            logs.log("snapshot_written", path=self.path, sessions=len(records), bytes=len(data),
                     seconds=f"{self.last['seconds']:.4f}", reason=reason)
            return self.last

    # ----------------------------------------------------------------- thread
    def start(self, z: zenoh.Session) -> None:
        """The ``@daemon/<id>/snapshot`` queryable on ``z``, and the periodic timer."""
        self._queryable = z.declare_queryable(
            wire.daemon_key(self.prefix, self.daemon_id, "snapshot"), self.on_query)
        if self.interval > 0:
            self._thread = threading.Thread(target=self._loop, name="frischd-snapshot",
                                            daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """End the timer (a write in progress finishes) and the queryable."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30.0)
        if self._queryable is not None:
            try:
                self._queryable.undeclare()
            except Exception:
                pass
            self._queryable = None

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                self.write("periodic")
            except Exception:
                pass        # counted and logged; try again next period

    def on_query(self, query: zenoh.Query) -> None:
        with query:
            try:
                info = self.write("request")
                query.reply(wire.daemon_key(self.prefix, self.daemon_id, "snapshot"),
                            wire.encode({"v": wire.VERSION, "daemon": self.daemon_id, **info}),
                            encoding=wire.MSGPACK_ENCODING)
            except Exception as exc:
                query.reply_err(wire.encode_error("snapshot_failed", repr(exc)),
                                encoding=wire.MSGPACK_ENCODING)

    def status(self) -> dict[str, Any]:
        """The ``snapshot`` part of the daemon's status reply."""
        last_time = self.last.get("time")
        return {"snapshot": {
            "path": self.path, "interval": self.interval, "count": self.count,
            "failures": self.failures, "last_error": self.last_error or None,
            "age": None if last_time is None else time.time() - last_time,
            "last_bytes": self.last.get("bytes"), "last_seconds": self.last.get("seconds"),
            "last_sessions": self.last.get("sessions"), "restored": self.restored,
            "carried": len(self.carried),
        }}
