"""The estimator micro-benchmarks behind ``frisch bench`` (:mod:`frisch.estimators.bench`)."""

from __future__ import annotations

from frisch import estimators
from frisch.estimators import bench


def test_every_kind_has_a_quick_case():
    cases = bench.all_cases(quick=True)
    assert {c.kind for c in cases} == set(estimators.kinds())
    assert {c.group for c in cases} >= {"static", "dynamic", "toolbox"}


def test_only_filters_by_kind_or_group():
    assert {c.kind for c in bench.all_cases(quick=True, only="rls")} == {"rls"}
    assert {c.group for c in bench.all_cases(quick=True, only="toolbox")} == {"toolbox"}


def test_run_cases_reports_the_ratio():
    case = bench.all_cases(quick=True, only="rls")[0]
    seen = []
    (row,) = bench.run_cases([case], min_seconds=0.003, progress=seen.append)
    assert seen == [case]
    assert row["kind"] == "rls" and row["baseline"] == "rfs"
    assert row["us_per_update"] > 0 and row["ratio"] > 0
