"""Named presets of ``frisch loadgen``: issue 12's Targets table, one ``--scenario`` each.

A :class:`Scenario` is a set of flag values (the preset), one or more
variants of it (``wildcard-busy`` runs exact and ``max_age=0.5``), and the
checks of its target row: each check reads a figure of one variant's result
and says whether it meets the target. Flags given on the command line
override the preset's values (``--duration 10`` for a quick run); ``--set``
values are added after the preset's.

:func:`run_scenario` runs every variant (a fresh :class:`LoadGen` each, so
with ``--spawn-daemon`` a fresh daemon each) and returns the checks and the
variants' full results; :func:`render_scenario` prints the checks as a table
with the target beside the measured figure, the raw zenoh figure of the same
run, and a pass/miss column.

>>> sorted(SCENARIOS)[:3]
['ingest-1row', 'ingest-batched', 'monitoring']
"""

from __future__ import annotations

import argparse
import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from frisch.clients.view import render_table

from ._args import given_flags
from ._setup import LoadgenError

Result = dict[str, Any]
DEFAULT_PUBLISH_INTERVAL = 0.1      # frischd's default publication period


def _flags(**kw: Any) -> dict[str, Any]:
    return kw


@dataclass(frozen=True)
class Check:
    """One target of a scenario: ``value(result, ns)`` -> figure; ``ok(value, result, ns)``."""

    name: str
    target: str
    value: Callable[[Result, argparse.Namespace], float | None]
    ok: Callable[[float, Result, argparse.Namespace], bool]
    fmt: str = "{:,.2f}"
    raw: Callable[[Result], str] | None = None
    variant: str = ""
    info: bool = False          # a figure shown beside the targets, not a target


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    flags: dict[str, Any]
    checks: tuple[Check, ...]
    variants: tuple[tuple[str, dict[str, Any]], ...] = (("", {}),)
    half_load: bool = False     # --rate = half the 1-row maximum measured just before
    issue_target: str = ""


# ------------------------------------------------------------------ figures
def _lat(field_: str, key: str = "p99") -> Callable[[Result, argparse.Namespace], float | None]:
    return lambda r, _ns: (r.get(field_) or {}).get(key)


def _get(name: str) -> Callable[[Result, argparse.Namespace], float | None]:
    return lambda r, _ns: r.get(name)


def _raw_rate(r: Result) -> str:
    b = r.get("baseline_messages_per_s")
    if b is None:
        return "-"
    ratio = r.get("ratio")
    return f"{b:,.0f} msg/s, {r.get('baseline_samples_per_s') or 0:,.0f} samples/s" + (
        f" (ratio {ratio:.2f})" if ratio is not None else "")


def _raw_query(r: Result) -> str:
    b = (r.get("baseline_query_latency_ms") or {}).get("p99")
    if b is None:
        return "-"
    ratio = r.get("query_p99_ratio")
    return f"raw queryable p99 {b:.2f} ms" + (f" (ratio {ratio:.2f})" if ratio else "")


def _publish_interval(ns: argparse.Namespace) -> float:
    return ns.publish_interval or DEFAULT_PUBLISH_INTERVAL


def _lost(variant: str = "") -> Check:
    return Check("lost (sent - accounted)", "0", _get("lost"), lambda v, _r, _n: v == 0,
                 fmt="{:,.0f}", variant=variant)


def _p99(target_ms: float, variant: str = "", label: str = "query p99 ms") -> Check:
    return Check(label, f"<= {target_ms:g} ms", _lat("query_latency_ms"),
                 lambda v, _r, _n: v <= target_ms, raw=_raw_query, variant=variant)


def _query_info(variant: str = "") -> Check:
    return Check("query p50 / max ms (info)", "-",
                 lambda r, _n: (r.get("query_latency_ms") or {}).get("p50"),
                 lambda *_: True, fmt="{:.2f}", variant=variant, info=True,
                 raw=lambda r: "max {:.2f} ms, service p99 {:.2f} ms, incomplete {}".format(
                     (r.get("query_latency_ms") or {}).get("max") or float("nan"),
                     (r.get("query_service_ms") or {}).get("p99") or float("nan"),
                     r.get("query_incomplete")))


def _complete(variant: str = "") -> Check:
    return Check("incomplete queries", "0", _get("query_incomplete"),
                 lambda v, _r, _n: v == 0, fmt="{:,.0f}", variant=variant)


SCENARIOS: dict[str, Scenario] = {}


def _add(s: Scenario) -> None:
    SCENARIOS[s.name] = s


_add(Scenario(
    "monitoring",
    "200 bbrf sessions (n=3, m=20), 1-row messages at 80 000 msg/s, 50 queries/s on one "
    "session, 2 watchers, 120 s",
    _flags(sessions=200, kind="bbrf", set=["n=3", "m=20"], rows=1, rate=80_000.0,
           duration=120.0, query_rate=50.0, query_target="one", watchers=2, baseline=True),
    (
        Check("held rate / asked rate", ">= 0.97", _get("held_fraction"),
              lambda v, _r, _n: v >= 0.97, fmt="{:.3f}",
              raw=lambda r: (f"held {r.get('held_messages_per_s') or 0:,.0f} msg/s; "
                             f"back-pressure waits {r.get('held_backpressure_waits')}; "
                             + _raw_rate(r))),
        _lost(),
        _p99(5.0),
        _query_info(),
        Check("update latency p99 ms", "<= 3 x publish_interval",
              _lat("update_latency_ms"),
              lambda v, _r, ns: v <= 3 * _publish_interval(ns) * 1e3,
              raw=lambda r: "p50 {:.1f} ms, max {:.1f} ms".format(
                  (r.get("update_latency_ms") or {}).get("p50") or float("nan"),
                  (r.get("update_latency_ms") or {}).get("max") or float("nan"))),
        Check("daemon RSS MB after the load (info)", "-", _get("daemon_rss_mb"),
              lambda *_: True, fmt="{:.1f}", info=True,
              raw=lambda r: f"{r.get('daemon_rss_after_create_mb') or 0:.1f} MB after "
                            f"creating the sessions; daemon CPU "
                            f"{r.get('daemon_cpu_percent') or 0:.0f} %"),
    ),
    issue_target="holds >= 97 % of the asked rate, 0 lost; query p99 <= 5 ms; "
                 "update latency p99 <= 3 x publish_interval"))

_add(Scenario(
    "query-half-load",
    "one-session queries (200/s) while ingesting half the 1-row maximum, measured just "
    "before on the same kind of daemon (give --rate to skip that measurement)",
    _flags(sessions=1, rows=1, query_rate=200.0, query_target="one", watchers=0,
           duration=10.0, baseline=True),
    (_p99(2.0), _query_info(), _lost(),
     Check("asked ingest msg/s (info)", "half the 1-row maximum", _get("rate"),
           lambda *_: True, fmt="{:,.0f}", info=True,
           raw=lambda r: f"held {r.get('held_messages_per_s') or 0:,.0f} msg/s"),
     Check("held rate / asked rate (info)", "-", _get("held_fraction"), lambda *_: True,
           fmt="{:.3f}", info=True, raw=_raw_rate)),
    half_load=True,
    issue_target="p99 <= 2 ms (moonshot 1 ms)"))

_WILD = _flags(sessions=1000, rows=10, rate=2000.0, query_target="all", query_rate=20.0,
               watchers=0, duration=10.0, baseline=True)
_add(Scenario(
    "wildcard-busy",
    "wildcard get over 1000 sessions that all change twice a second (10-row messages at "
    "2000 msg/s), 20 queries/s; exact, and with max_age=0.5; one reply per session, and "
    "one bundle reply (?bundle)",
    _WILD,
    (_p99(20.0, "exact", "exact: query p99 ms"), _complete("exact"), _query_info("exact"),
     _p99(10.0, "max_age=0.5", "max_age=0.5: query p99 ms"), _complete("max_age=0.5"),
     _query_info("max_age=0.5"),
     _p99(20.0, "exact, bundle", "exact, bundle: query p99 ms"), _complete("exact, bundle"),
     _query_info("exact, bundle"),
     _p99(10.0, "max_age=0.5, bundle", "max_age=0.5, bundle: query p99 ms"),
     _complete("max_age=0.5, bundle"), _query_info("max_age=0.5, bundle")),
    variants=(("exact", {}), ("max_age=0.5", {"query_max_age": 0.5}),
              ("exact, bundle", {"query_bundle": True}),
              ("max_age=0.5, bundle", {"query_max_age": 0.5, "query_bundle": True})),
    issue_target="exact p99 <= 20 ms; with max_age=0.5 p99 <= 10 ms (per-session replies; "
                 "the bundle variants ask for one reply carrying all 1000, ?bundle)"))

_add(Scenario(
    "wildcard-idle",
    "wildcard get over 1000 sessions fed slowly (10-row messages at 100 msg/s), 20 "
    "queries/s; the baseline is a raw zenoh queryable answering the same 1000 replies",
    dict(_WILD, rate=100.0),
    (Check("query p99 / raw queryable p99", "<= 1.3", _get("query_p99_ratio"),
           lambda v, _r, _n: v <= 1.3, raw=_raw_query),
     _complete(), _query_info()),
    issue_target="p99 <= 1.3 x a raw zenoh queryable answering the same 1000 replies "
                 "in the same run"))

_add(Scenario(
    "ingest-1row",
    "1-row messages into 1 session, as fast as possible, vs raw zenoh",
    _flags(sessions=1, rows=1, rate=0.0, watchers=0, duration=10.0, baseline=True),
    (Check("service / raw zenoh", ">= 0.6", _get("ratio"), lambda v, _r, _n: v >= 0.6,
           raw=_raw_rate),
     _lost(),
     Check("accounted msg/s (info)", "-", _get("accounted_messages_per_s"), lambda *_: True,
           fmt="{:,.0f}", info=True,
           raw=lambda r: f"held {r.get('held_messages_per_s') or 0:,.0f} msg/s, "
                         f"back-pressure waits {r.get('daemon_backpressure_waits')}")),
    issue_target=">= 0.6 x raw zenoh in the same run, 0 lost"))

_add(Scenario(
    "ingest-batched",
    "100-row messages into 100 bbrf sessions (n=3, m=20), as fast as possible, vs raw zenoh",
    _flags(sessions=100, kind="bbrf", set=["n=3", "m=20"], rows=100, rate=0.0, watchers=0,
           duration=10.0, baseline=True),
    (Check("service / raw zenoh", ">= 0.5", _get("ratio"), lambda v, _r, _n: v >= 0.5,
           raw=_raw_rate),
     _lost(),
     Check("accounted samples/s (info)", "-", _get("accounted_samples_per_s"),
           lambda *_: True, fmt="{:,.0f}", info=True,
           raw=lambda r: f"back-pressure waits {r.get('daemon_backpressure_waits')}")),
    issue_target=">= 0.5 x raw zenoh in the same run, 0 lost"))

_add(Scenario(
    "sessions-10k",
    "10 000 bbrf sessions in one daemon: creation rate and RSS",
    _flags(sessions=10_000, kind="bbrf", create_only=True),
    (Check("daemon RSS MB", "<= 200", _get("daemon_rss_mb"), lambda v, _r, _n: v <= 200,
           fmt="{:.1f}", raw=lambda r: f"{r.get('daemon_rss_per_session_kb') or 0:.1f} KB "
                                       "per session"),
     Check("sessions created/s", ">= 1000", _get("create_sessions_per_s"),
           lambda v, _r, _n: v >= 1000, fmt="{:,.0f}")),
    issue_target="RSS <= 200 MB, creation >= 1000/s"))


# ------------------------------------------------------------------ running
def scenario_list() -> str:
    rows = [(s.name, s.description, s.issue_target) for s in SCENARIOS.values()]
    return render_table(("scenario", "what", "target"), rows)


def preset_namespace(args: argparse.Namespace, scenario: Scenario,
                     variant: dict[str, Any]) -> argparse.Namespace:
    """``args`` with the preset's (and the variant's) values for every flag not given."""
    ns = copy.copy(args)
    given = given_flags(args)
    for dest, value in {**scenario.flags, **variant}.items():
        if dest == "set":
            ns.set = list(value) + list(args.set or [])
        elif dest not in given:
            setattr(ns, dest, value)
    ns.scenario = None
    return ns


@dataclass
class ScenarioRun:
    scenario: Scenario
    runs: dict[str, Result] = field(default_factory=dict)
    namespaces: dict[str, argparse.Namespace] = field(default_factory=dict)

    def checks(self) -> list[dict[str, Any]]:
        out = []
        for c in self.scenario.checks:
            r = self.runs.get(c.variant)
            ns = self.namespaces.get(c.variant)
            value = None if r is None or ns is None else c.value(r, ns)
            passed = None if value is None or ns is None or r is None else bool(
                c.ok(value, r, ns))
            out.append({"variant": c.variant, "check": c.name, "target": c.target,
                        "value": value,
                        "measured": "-" if value is None else c.fmt.format(value),
                        "raw": c.raw(r) if (c.raw is not None and r is not None) else "-",
                        "pass": None if c.info else passed, "info": c.info})
        return out


def run_scenario(args: argparse.Namespace, parse_set: Callable[[list[str] | None], dict],
                 run: Callable[[argparse.Namespace, dict], Result],
                 note: Callable[[str], None] = lambda _s: None) -> ScenarioRun:
    """Every variant of ``--scenario`` (``run(ns, overrides)`` is one LoadGen run)."""
    name = args.scenario
    if name not in SCENARIOS:
        raise LoadgenError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)} "
                           "('--scenario list')")
    sc = SCENARIOS[name]
    out = ScenarioRun(sc)
    half_rate = None
    if sc.half_load and "rate" not in given_flags(args):
        ns = preset_namespace(args, SCENARIOS["ingest-1row"], {"baseline": False})
        ns.duration = min(args.duration if "duration" in given_flags(args) else 10.0, 10.0)
        note(f"{name}: measuring the 1-row maximum ({ns.duration:g} s) ...")
        r = run(ns, parse_set(ns.set))
        out.runs["1-row maximum"], out.namespaces["1-row maximum"] = r, ns
        half_rate = max(1.0, float(r.get("accounted_messages_per_s") or 2.0) / 2.0)
    for label, variant in sc.variants:
        v = dict(variant)
        if half_rate is not None:
            v["rate"] = round(half_rate)
        ns = preset_namespace(args, sc, v)
        note(f"{name}{' ' + label if label else ''}: running ...")
        out.runs[label] = run(ns, parse_set(ns.set))
        out.namespaces[label] = ns
    return out


def scenario_result(sr: ScenarioRun) -> dict[str, Any]:
    """The ``--json`` output of a scenario: its checks, and each variant's full result."""
    checks = sr.checks()
    return {"v": 1, "scenario": sr.scenario.name, "target": sr.scenario.issue_target,
            "passed": all(c["pass"] for c in checks if not c["info"]),
            "checks": checks, "runs": sr.runs}


def render_scenario(res: dict[str, Any]) -> str:
    rows = []
    for c in res["checks"]:
        mark = "-" if c["info"] else ("pass" if c["pass"] else "MISS")
        label = f"{c['variant']}: {c['check']}" if c["variant"] and not c["check"].startswith(
            c["variant"]) else c["check"]
        rows.append((label, c["target"], c["measured"], c["raw"], mark))
    head = f"scenario {res['scenario']}: {res['target']}\n"
    return head + render_table(("figure", "target", "measured", "raw zenoh, same run",
                                "pass/miss"), rows)
