"""``frisch watch``: a live terminal view of the sessions matching a key expression.

A table (name, kind, samples, rate, age, main estimate, a sparkline of a chosen
value, flags such as ``EMPTY`` / ``unidentifiable`` / ``not-ready``, stream
errors) refreshed in place from estimate publications, and for one session a
small chart: one sparkline per estimated quantity with its current value and
range.

:class:`WatchState` is fed publication bodies (``{"name", "kind", "time",
"estimate"}``) and :func:`render_frame` is pure (state -> text), so a frame can
be rendered from a recorded set of publications in tests.
"""

from __future__ import annotations

import argparse
import collections
import re
import shutil
import sys
import threading
import time
from typing import Any

from ._format import flags as est_flags
from ._format import fmt_number, main_value, render_table, summary
from ._sparkline import sparkline

TRAIL = 60               # values kept per sparkline
MAX_CHARTED = 8          # sessions whose per-quantity trails are kept
CHART_KEYS = ("sigma_y", "sigma_u", "sigma_e", "sigma_w", "box_volume", "simplex_volume")
MAX_CHART_COMPONENTS = 8
ESTIMATE_CELL = 44
SEED_HISTORY_MAX_SESSIONS = 50
_SPEC = re.compile(r"^([A-Za-z_][\w-]*)(?:\[(\d+)\])?$")


# ------------------------------------------------------------------ values
def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v)


def _samples(est: dict[str, Any]) -> int:
    value = _number(est.get("samples", est.get("stream_samples")))
    return int(value) if value is not None else 0


def pick(est: dict[str, Any], spec: str | None) -> float | None:
    """The value ``spec`` names (``key`` or ``key[i]``; None: main key, first component)."""
    if spec:
        m = _SPEC.match(spec)
        if not m:
            return None
        value, index = est.get(m.group(1)), m.group(2)
    else:
        _, value = main_value(est)
        index = None
    if isinstance(value, list):
        i = int(index) if index is not None else 0
        value = value[i] if i < len(value) else None
        while isinstance(value, list) and value:       # vertices: first coordinate
            value = value[0]
    elif index is not None:
        return None
    return _number(value)


def chart_quantities(est: dict[str, Any]) -> list[tuple[str, float | None]]:
    """``[(label, value)]`` drawn in the one-session chart: main vector, noise, volumes."""
    out: list[tuple[str, float | None]] = []
    key, value = main_value(est)
    if isinstance(value, list):
        out += [(f"{key}[{i}]", _number(v)) for i, v in enumerate(value[:MAX_CHART_COMPONENTS])]
    elif key:
        out.append((key, _number(value)))
    for k in CHART_KEYS:
        v = est.get(k)
        if isinstance(v, list) and len(v) == 1:
            v = v[0]
        if _number(v) is not None:
            out.append((k, _number(v)))
    return out


class WatchState:
    """Latest publication per session, update rates and sparkline trails.

    ``spark`` names the value the table's trend column follows (``key`` or
    ``key[i]``; default: the main estimate's first component). ``chart`` names a
    session whose every quantity is trailed (others are trailed while at most
    :data:`MAX_CHARTED` sessions are known).
    """

    def __init__(self, spark: str | None = None, chart: str | None = None,
                 keep: int = TRAIL) -> None:
        self.spark = spark
        self.chart = chart
        self.keep = keep
        self.latest: dict[str, dict[str, Any]] = {}
        self.rates: dict[str, float] = {}
        self.trails: dict[str, collections.deque] = {}
        self.charts: dict[str, dict[str, collections.deque]] = {}
        self.updates = 0
        self._prev: dict[str, tuple[float, int]] = {}     # (time, samples) at last rate step
        self._last_samples: dict[str, int] = {}
        self.lock = threading.Lock()
        self.changed = threading.Event()

    def add(self, body: dict[str, Any], now: float | None = None) -> None:
        """Account for one publication (or query reply) body."""
        if not isinstance(body, dict) or "name" not in body:
            return
        now = float(body.get("time", time.time())) if now is None else now
        name = str(body["name"])
        est = body.get("estimate") if isinstance(body.get("estimate"), dict) else {}
        samples = _samples(est)
        with self.lock:
            self._observe(name, now, samples)
            if self._last_samples.get(name) != samples or name not in self.latest:
                self._trail(name, est)
            self._last_samples[name] = samples
            self.latest[name] = body
            self.updates += 1
        self.changed.set()

    def add_history(self, body: dict[str, Any]) -> None:
        """Seed rates and trails from a query reply's ``history`` (oldest first)."""
        name = str(body["name"])
        with self.lock:
            for item in body.get("history") or []:
                est = item.get("estimate") if isinstance(item, dict) else None
                t = _number(item.get("time")) if isinstance(item, dict) else None
                if not isinstance(est, dict) or t is None:
                    continue
                samples = _samples(est)
                self._observe(name, t, samples)
                self._trail(name, est)
                self._last_samples[name] = samples

    def _observe(self, name: str, t: float, samples: int) -> None:
        """Rate bookkeeping: samples per second between publications that added samples."""
        prev = self._prev.get(name)
        if prev is None or samples < prev[1]:            # first sight, or a reset
            self._prev[name] = (t, samples)
            return
        if t <= prev[0] or samples == prev[1]:           # same estimate again (a query)
            return
        rate = (samples - prev[1]) / (t - prev[0])
        old = self.rates.get(name)
        self.rates[name] = rate if old is None else 0.7 * old + 0.3 * rate
        self._prev[name] = (t, samples)

    def _trail(self, name: str, est: dict[str, Any]) -> None:
        self.trails.setdefault(name, collections.deque(maxlen=self.keep)).append(
            pick(est, self.spark))
        if name == self.chart or (self.chart is None and
                                  (name in self.charts or len(self.charts) < MAX_CHARTED)):
            chart = self.charts.setdefault(name, {})
            for label, value in chart_quantities(est):
                chart.setdefault(label, collections.deque(maxlen=self.keep)).append(value)


# ------------------------------------------------------------------ frames
def _errors_cell(stream: dict[str, Any]) -> str:
    n = int(_number(stream.get("errors")) or 0)
    if not n:
        return "0"
    codes = stream.get("error_codes") or {}
    top = max(codes, key=codes.get) if codes else ""
    return f"{n} {top}".strip()


def _flags_cell(est: dict[str, Any]) -> str:
    fl = [f for f in est_flags(est) if not f.startswith("errors=")]
    if est.get("ready") is False and est.get("reason"):
        fl.append(f"({est['reason']})")
    return " ".join(fl) or "ok"


def _clip(text: str, width: int) -> str:
    return text if len(text) <= width else text[:max(0, width - 1)] + "…"


def _age(now: float, t: Any) -> str:
    t = _number(t)
    if t is None:
        return "-"
    dt = max(0.0, now - t)
    return f"{dt:.1f}s" if dt < 60 else f"{dt / 60:.0f}m"


def render_frame(state: WatchState, keyexpr: str = "", *, now: float | None = None,
                 width: int | None = None, height: int | None = None,
                 chart: str | None = None, ascii: bool = False, spark_width: int = 20) -> str:
    """One frame of text: header, session table, and a chart for one session.

    ``chart`` names the charted session (default: the state's, or the only
    session when exactly one matches). ``width``/``height`` clip the frame to a
    terminal; None leaves it unclipped.
    """
    now = time.time() if now is None else now
    with state.lock:
        items = sorted(state.latest.items())
        rates = dict(state.rates)
        trails = {k: list(v) for k, v in state.trails.items()}
        chart = chart or state.chart or (items[0][0] if len(items) == 1 else None)
        chart_trails = {k: list(v) for k, v in state.charts.get(chart, {}).items()} \
            if chart else {}
        updates = state.updates
    clock = time.strftime("%H:%M:%S", time.localtime(now))
    head = (f"frisch watch {keyexpr}  {len(items)} session{'s' * (len(items) != 1)}  "
            f"{updates} updates  {clock}")
    if not items:
        return head + "\nwaiting for estimate publications..."
    trend = f"trend {state.spark or _main_label([b for _, b in items])}"
    rows = []
    for name, body in items:
        est = body.get("estimate") or {}
        key, value = main_value(est)
        stream = est.get("stream") or {}
        rows.append((
            name, body.get("kind", ""), est.get("samples", 0),
            f"{rates[name]:.0f}/s" if name in rates else "-",
            _age(now, stream.get("last_update") or body.get("time")),
            _clip(f"{key}={fmt_number(value)}", ESTIMATE_CELL) if key else "-",
            _spark(trails.get(name, []), spark_width, ascii) or "-",
            _flags_cell(est),
            _errors_cell(stream),
        ))
    table = render_table(("name", "kind", "samples", "rate", "age", "estimate", trend, "flags",
                    "errors"), rows).split("\n")
    chart_lines = _chart(items, chart, chart_trails, ascii) if chart else []
    if height is not None:
        room = max(3, height - 1 - len(chart_lines))
        if len(table) > room:
            hidden = len(table) - (room - 1)
            table = table[:room - 1] + [f"… {hidden} more sessions (narrow the key expression)"]
    lines = [head, *table, *chart_lines]
    if width is not None:
        lines = [_clip(line, width) for line in lines]
    return "\n".join(lines)


def _spark(values: list[float | None], width: int, ascii: bool) -> str:
    """The last ``width`` values, scaled to the range of the whole trail."""
    nums = [v for v in values if v is not None]
    lo, hi = (min(nums), max(nums)) if nums else (None, None)
    return sparkline(values, width, ascii=ascii, lo=lo, hi=hi)


def _main_label(bodies: list[dict[str, Any]]) -> str:
    labels = set()
    for body in bodies:
        key, value = main_value(body.get("estimate") or {})
        labels.add(f"{key}[0]" if isinstance(value, list) else key or "-")
    return labels.pop() if len(labels) == 1 else "main[0]"


def _chart(items: list[tuple[str, dict[str, Any]]], name: str,
           trails: dict[str, list[float | None]], ascii: bool, width: int = 40) -> list[str]:
    body = dict(items).get(name)
    if body is None:
        return ["", f"{name}: no publication yet"]
    est = body.get("estimate") or {}
    out = ["", f"{name} ({body.get('kind', '')}): {summary(est)}"]
    if not trails:
        return out + ["  (no numeric quantities to chart)"]
    label_w = max(len(k) for k in trails)
    for label, values in trails.items():
        nums = [v for v in values if v is not None]
        rng = f"[{fmt_number(min(nums))} .. {fmt_number(max(nums))}]" if nums else ""
        current = fmt_number(values[-1]) if values else "-"
        out.append(f"  {label:<{label_w}}  {_spark(values, width, ascii):<{width}}  "
                   f"{current:>10}  {rng}")
    return out


# ------------------------------------------------------------------ terminal loop
HIDE_CURSOR, SHOW_CURSOR, HOME, CLEAR_LINE, CLEAR_DOWN = \
    "\x1b[?25l", "\x1b[?25h", "\x1b[H", "\x1b[K", "\x1b[J"


def paint(frame: str, out: Any, tty: bool) -> None:
    """Redraw in place on a terminal (cursor home, clear each line's tail); else append."""
    if tty:
        out.write(HOME + (CLEAR_LINE + "\n").join(frame.split("\n")) + CLEAR_LINE + CLEAR_DOWN)
    else:
        out.write(frame + "\n\n")
    out.flush()


def _seed(client: Any, state: WatchState, keyexpr: str) -> None:
    got = client.get(keyexpr)
    if got and len(got) <= SEED_HISTORY_MAX_SESSIONS:
        try:
            got = client.get(keyexpr, history=state.keep)
        except Exception:               # an older daemon: trails start empty
            pass
    for body in got.values():
        state.add_history(body)
        state.add(body)


def run_watch(client: Any, args: argparse.Namespace, out: Any = None) -> int:
    """``frisch watch``: seed from a query, then follow publications until stopped."""
    out = out or sys.stdout
    ascii_only = bool(getattr(args, "ascii", False)) or \
        "utf" not in (getattr(out, "encoding", None) or "utf-8").lower()
    state = WatchState(spark=getattr(args, "spark", None), chart=getattr(args, "chart", None))
    _seed(client, state, args.keyexpr)
    tty = bool(getattr(out, "isatty", lambda: False)())

    def frame() -> str:
        size = shutil.get_terminal_size() if tty else None
        return render_frame(state, args.keyexpr, ascii=ascii_only,
                            width=size.columns if size else None,
                            height=size.lines - 1 if size else None)

    if args.once:
        out.write(render_frame(state, args.keyexpr, ascii=ascii_only) + "\n")
        out.flush()
        return 0

    def on_update(body: dict[str, Any]) -> None:
        state.add(body)
        if args.lines:
            out.write(f"{body['name']}  {summary(body.get('estimate') or {})}\n")
            out.flush()

    sub = client.watch(args.keyexpr, on_update)
    deadline = time.monotonic() + args.duration if args.duration else None
    refresh = max(0.05, float(getattr(args, "refresh", None) or 0.5))

    def remaining() -> float:
        return refresh if deadline is None else max(0.0, deadline - time.monotonic())

    if tty and not args.lines:
        out.write(HIDE_CURSOR)
    try:
        while True:
            state.changed.wait(min(refresh, remaining()))
            if deadline is not None and time.monotonic() >= deadline:
                break
            if args.lines:
                state.changed.clear()
                continue
            if tty or state.changed.is_set():   # a terminal repaints for the age column
                state.changed.clear()
                paint(frame(), out, tty)
                time.sleep(min(refresh, remaining()))   # at most one repaint per period
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
        if tty and not args.lines:
            out.write(SHOW_CURSOR + "\n")
            out.flush()
    return 0


def add_watch_arguments(s: argparse.ArgumentParser) -> None:
    """The flags :func:`run_watch` reads (after ``keyexpr``), on the ``watch`` subparser."""
    s.add_argument("--once", action="store_true", help="print one frame and exit")
    s.add_argument("--duration", type=float, default=0.0, help="stop after SECONDS (0: never)")
    s.add_argument("--lines", action="store_true", help="one line per update instead of a table")
    s.add_argument("--spark", metavar="KEY", help="value the trend column follows: a key or "
                   "key[i] (default: the main estimate's first component)")
    s.add_argument("--chart", metavar="NAME", help="chart every quantity of this session "
                   "(default: the only session, when one matches)")
    s.add_argument("--refresh", type=float, default=0.5, metavar="SECONDS",
                   help="repaint period (0.5)")
    s.add_argument("--ascii", action="store_true", help="ASCII sparklines (no Unicode blocks)")

