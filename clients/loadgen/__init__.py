"""``frisch loadgen``: drive a daemon and report what sizing a deployment needs.

:class:`LoadGen` runs the phases (daemon, create sessions, publish while
querying and watching, drain, optional raw-zenoh baseline, clean up) from the
parsed flags (:func:`add_arguments`, checked by :func:`validate`) and returns
the result fields that ``frisch loadgen --json`` prints; :func:`render_report`
is the table printed without ``--json``. Publishers, the querier and the
baseline sink are separate processes (multiprocessing, spawn); every wait is
bounded. Query latency runs from each query's intended send time and goes
into an HDR histogram (:class:`LatencyHistogram`, :func:`run_schedule`);
``--scenario NAME`` runs a named preset of the service's targets
(:data:`SCENARIOS`, :func:`run_scenario`, :func:`render_scenario`).

>>> session_names("loadgen/run1", 3)
['loadgen/run1/s00000', 'loadgen/run1/s00001', 'loadgen/run1/s00002']
>>> assign(["a", "b", "c"], 2)
[['a', 'c'], ['b']]
>>> latency_summary([0.001, 0.002, 0.003])["p50"]
2.0
"""

from ._args import (
    MAX_DURATION,
    MAX_PUBLISHERS,
    MAX_SESSIONS,
    MAX_WATCHERS,
    add_arguments,
    validate,
)
from ._daemon import SpawnedDaemon, free_port
from ._latency import LatencyHistogram, queries_due, run_schedule
from ._publisher import PayloadRing, make_data, ring_rows
from ._report import LATENCY_KEYS, finite_or_none, render_report
from ._run import LoadGen
from ._scenarios import (
    SCENARIOS,
    Scenario,
    preset_namespace,
    render_scenario,
    run_scenario,
    scenario_list,
    scenario_result,
)
from ._setup import LoadgenError, assign, pipelined, resolve_config, session_names
from ._stats import Decimator, ProcProbe, latency_summary, match_update_latency
from ._watch import MAX_ARRIVALS, Watchers
from ._workers import WorkerError

__all__ = [
    "LATENCY_KEYS",
    "SCENARIOS",
    "MAX_ARRIVALS",
    "MAX_DURATION",
    "MAX_PUBLISHERS",
    "MAX_SESSIONS",
    "MAX_WATCHERS",
    "Decimator",
    "LatencyHistogram",
    "LoadGen",
    "LoadgenError",
    "PayloadRing",
    "ProcProbe",
    "Scenario",
    "SpawnedDaemon",
    "Watchers",
    "WorkerError",
    "add_arguments",
    "assign",
    "finite_or_none",
    "free_port",
    "latency_summary",
    "make_data",
    "match_update_latency",
    "pipelined",
    "preset_namespace",
    "queries_due",
    "render_report",
    "render_scenario",
    "resolve_config",
    "ring_rows",
    "run_scenario",
    "run_schedule",
    "scenario_list",
    "scenario_result",
    "session_names",
    "validate",
]
