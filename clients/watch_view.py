"""``frisch watch``: a table of sessions refreshed in place from estimate publications.

:func:`render_frame` is pure (latest publication per session -> text), so a
frame can be rendered from a recorded set of publications in tests.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from typing import Any

from wire.summary import flags as est_flags
from wire.summary import fmt_number, main_value

from .table import render


class WatchState:
    """Latest publication per session, plus an update-rate estimate."""

    def __init__(self) -> None:
        self.latest: dict[str, dict[str, Any]] = {}
        self.rates: dict[str, float] = {}
        self._prev: dict[str, tuple[float, int]] = {}
        self.lock = threading.Lock()

    def add(self, body: dict[str, Any], now: float | None = None) -> None:
        now = body.get("time", time.time()) if now is None else now
        name = body["name"]
        samples = int(body.get("estimate", {}).get("samples", 0))
        with self.lock:
            prev = self._prev.get(name)
            if prev is not None and now > prev[0]:
                rate = (samples - prev[1]) / (now - prev[0])
                old = self.rates.get(name)
                self.rates[name] = rate if old is None else 0.7 * old + 0.3 * rate
            self._prev[name] = (now, samples)
            self.latest[name] = body


def render_frame(state: WatchState, keyexpr: str = "") -> str:
    with state.lock:
        items = sorted(state.latest.items())
        rates = dict(state.rates)
    rows = []
    for name, body in items:
        est = body.get("estimate", {})
        key, value = main_value(est)
        stream = est.get("stream") or {}
        rows.append((
            name, body.get("kind", ""), est.get("samples", 0),
            f"{rates[name]:.0f}/s" if name in rates else "-",
            f"{key}={fmt_number(value)}" if key else "-",
            " ".join(est_flags(est)) or "ok",
            stream.get("errors", 0),
        ))
    head = f"frisch watch {keyexpr}  ({len(rows)} sessions, {time.strftime('%H:%M:%S')})"
    if not rows:
        return head + "\nwaiting for estimate publications..."
    return head + "\n" + render(("name", "kind", "samples", "rate", "estimate", "flags",
                                 "errors"), rows)


def run_watch(client, args: argparse.Namespace) -> int:
    state = WatchState()
    for body in client.get(args.keyexpr).values():    # initial frame from a query
        state.add(body)
    if args.once:
        print(render_frame(state, args.keyexpr))
        return 0
    stop = threading.Event()

    def on_update(body: dict[str, Any]) -> None:
        state.add(body)
        if args.lines:
            from wire.summary import summary

            print(f"{body['name']}  {summary(body['estimate'])}", flush=True)

    sub = client.watch(args.keyexpr, on_update)
    deadline = time.monotonic() + args.duration if args.duration else None
    tty = sys.stdout.isatty()
    try:
        while not stop.wait(0.5):
            if deadline is not None and time.monotonic() >= deadline:
                break
            if not args.lines:
                frame = render_frame(state, args.keyexpr)
                if tty:
                    sys.stdout.write("\x1b[H\x1b[2J" + frame + "\n")
                else:
                    sys.stdout.write(frame + "\n\n")
                sys.stdout.flush()
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
    return 0
