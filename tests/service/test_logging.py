"""Logs through the stdlib ``logging``: module loggers, the logfmt formatter, the rate-limit
filter, frischd's own handler, and an embedding application's handlers."""

from __future__ import annotations

import logging
import subprocess
import sys

import numpy as np

from frisch import wire
from frisch.service import Daemon, DaemonConfig, logs
from tests.e2e_support import ROOT


class Capture(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def test_an_embedding_application_attaches_its_own_handler() -> None:
    cap = Capture()
    frisch_logger = logging.getLogger("frisch")
    frisch_logger.addHandler(cap)
    try:
        d = Daemon(DaemonConfig(id="log-embed", listen=[])).start()
        try:
            d.registry.add("emb/a", "frisch", {"n": 3})
            d.ingest.process([(wire.channel_key("frisch", "emb/a", "samples"),
                               wire.encode_samples(np.ones((2, 5))))])
        finally:
            d.stop()
    finally:
        frisch_logger.removeHandler(cap)
    by_event = {r.event: r for r in cap.records if hasattr(r, "event")}
    started = by_event["daemon_started"]
    assert started.name == "frisch.service.daemon" and started.levelno == logging.INFO
    assert started.fields["id"] == "log-embed"
    bad = by_event["bad_samples"]
    assert bad.name == "frisch.service.ingest" and bad.levelno == logging.WARNING
    assert bad.fields["session"] == "emb/a" and bad.fields["code"] == "bad_width"
    # the message is the logfmt body, so any formatter shows something useful
    assert "event=bad_samples" in bad.getMessage() and "code=bad_width" in bad.getMessage()
    assert "daemon_stopped" in by_event


def test_logfmt_formatter() -> None:
    rec = logging.LogRecord("frisch.service.x", logging.WARNING, __file__, 1, "%s", ("m",), None)
    rec.event, rec.fields, rec.created = "bad_samples", {"session": "a b", "code": "c",
                                                         "none": None}, 1700000000.1234
    line = logs.LogfmtFormatter().format(rec)
    assert line == 'ts=1700000000.123 level=warn event=bad_samples session="a b" code=c'
    plain = logging.LogRecord("other", logging.ERROR, __file__, 1, "hello %s", ("x",), None)
    plain.created = 1.0
    assert logs.LogfmtFormatter().format(plain) == \
        "ts=1.000 level=error event=log logger=other message=\"hello x\""


def test_rate_limit_filter_counts_what_it_suppressed() -> None:
    f = logs.RateLimitFilter(interval=1.0)

    def rec(t: float, key=("e", "s", "c")) -> logging.LogRecord:
        r = logging.LogRecord("frisch.x", logging.WARNING, __file__, 1, "", (), None)
        r.created, r.limit_key = t, key
        return r

    assert f.filter(rec(100.0))
    assert [f.filter(rec(100.0 + i / 10)) for i in range(1, 5)] == [False] * 4
    assert f.filter(rec(100.2, key=("e", "other", "c")))       # another session: its own
    later = rec(101.5)
    assert f.filter(later) and later.suppressed == 4
    plain = logging.LogRecord("frisch.x", logging.INFO, __file__, 1, "", (), None)
    assert f.filter(plain)                                       # no limit_key: passes


def test_rate_limit_holds_for_any_handler() -> None:
    cap = Capture()
    lg = logging.getLogger("frisch")
    lg.addHandler(cap)
    try:
        for _ in range(50):
            logs.log("flood_test", "warn", limit_key=("s-flood", "c"), session="s-flood",
                     code="c")
    finally:
        lg.removeHandler(cap)
    assert len([r for r in cap.records if getattr(r, "event", "") == "flood_test"]) == 1


def test_levels_and_no_output_without_a_handler(capfd) -> None:
    logs.remove_handler()
    logs.set_level("info")
    logs.log("quiet_test", "error", code="x")        # NullHandler: nothing printed
    assert "quiet_test" not in capfd.readouterr().err
    cap = Capture()
    logging.getLogger("frisch").addHandler(cap)
    try:
        logs.set_level("warn")
        logs.log("info_test", "info")
        logs.log("warn_test", "warn")
    finally:
        logs.set_level("info")
        logging.getLogger("frisch").removeHandler(cap)
    assert [r.event for r in cap.records] == ["warn_test"]


def test_frischd_installs_its_stderr_handler() -> None:
    code = ("import sys; from frisch.service.main import main; "
            "sys.exit(main(['--no-listen', '--id', 'log-x', '--snapshot', '/nonexistent/d/f']))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2 and "snapshot" in out.stderr
    code = ("import sys, threading, os, signal; from frisch.service.main import main; "
            "threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGTERM)).start(); "
            "sys.exit(main(['--no-listen', '--id', 'log-y']))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("ts=")]
    assert any("level=info event=daemon_started id=log-y" in ln for ln in lines), out.stderr
    assert any("event=daemon_stopped" in ln for ln in lines)
