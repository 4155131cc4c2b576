"""Freed heap pages go back to the kernel (:mod:`frisch.service.memory`, issue 12's RSS bound)."""

from __future__ import annotations

import contextlib
import os
import threading
import time

import pytest

from frisch.service import Daemon, DaemonConfig
from frisch.service.config import ConfigError
from frisch.service.main import build_parser, config_from_args
from frisch.service.memory import Trimmer, glibc_trim
from tests.e2e_support import connect_client, endpoint, free_port

PAGE = os.sysconf("SC_PAGE_SIZE")


def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE


@pytest.mark.skipif(glibc_trim() is None, reason="the C library has no malloc_trim (not glibc)")
def test_a_trim_hands_back_the_pages_a_fragmented_heap_keeps():
    """64 KiB blocks (heap, not mmap), one in 16 kept: glibc keeps the freed pages
    between them resident until ``malloc_trim`` madvises them away."""
    blocks = [b"\x01" * 65536 for _ in range(1600)]              # ~100 MiB, written
    kept = blocks[::16]
    del blocks
    before = _rss()
    trimmer = Trimmer(0.0)
    assert trimmer.trim_once() is True
    after = _rss()
    freed = 1500 * 65536
    assert before - after >= freed // 2, (before, after)
    st = trimmer.status()["memory"]
    assert st["available"] is True and st["trims"] == 1 and st["released"] == 1
    assert st["trim_max_ms"] > 0
    assert len(kept) == 100


def test_the_trimmer_calls_every_interval_and_stops():
    calls: list[float] = []
    done = threading.Event()

    def trim() -> int:
        calls.append(time.monotonic())
        if len(calls) >= 3:
            done.set()
        return 0

    t = Trimmer(0.01, trim=trim)
    t.start()
    assert done.wait(5.0)
    t.stop()
    n = len(calls)
    time.sleep(0.05)
    assert len(calls) == n                                  # stopped: no call after stop()
    st = t.status()["memory"]
    assert st["trims"] == n and st["released"] == 0 and st["malloc_trim_interval"] == 0.01


def test_interval_zero_starts_no_thread_and_a_raising_trim_ends_it():
    calls: list[int] = []
    off = Trimmer(0.0, trim=lambda: calls.append(1) or 1)
    off.start()
    time.sleep(0.05)
    assert calls == [] and off._thread is None

    def broken() -> int:
        calls.append(1)
        raise OSError("no")

    t = Trimmer(0.005, trim=broken)
    t.start()
    time.sleep(0.1)
    assert calls == [1]                                      # logged once, then no more calls
    t.stop()


def test_the_interval_is_validated_and_has_a_flag():
    for bad in (-1.0, float("nan"), "10"):
        with pytest.raises(ConfigError, match="malloc_trim_interval"):
            DaemonConfig(listen=[], malloc_trim_interval=bad).validate()   # type: ignore[arg-type]
    assert DaemonConfig().malloc_trim_interval == 10.0
    args = build_parser().parse_args(["--malloc-trim-interval", "0"])
    assert config_from_args(args).malloc_trim_interval == 0.0


@pytest.mark.skipif(glibc_trim() is None, reason="the C library has no malloc_trim (not glibc)")
def test_a_running_daemon_trims_and_says_so_in_its_status():
    ep = endpoint(free_port())
    with contextlib.ExitStack() as stack:
        d = Daemon(DaemonConfig(id="trim", listen=[ep], malloc_trim_interval=0.05)).start()
        stack.callback(d.stop)
        c = connect_client(ep)
        stack.callback(c.close)
        deadline = time.monotonic() + 10.0
        st = c.status()[0]
        while st["memory"]["trims"] < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
            st = c.status()[0]
    mem = st["memory"]
    assert mem["available"] is True and mem["malloc_trim_interval"] == 0.05
    assert mem["trims"] >= 2 and mem["trim_seconds"] > 0
