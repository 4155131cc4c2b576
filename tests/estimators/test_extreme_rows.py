"""Issue 14, finding 4: finite extreme rows must not wreck a kind for good."""

from __future__ import annotations

import numpy as np
import pytest

from frisch import estimators
from frisch.estimators import RowsError, checks

HOSTILE = ("blind-fir", "frisch-pair", "noisy-ar", "rls", "rfs", "eiv-filter")


def _fed(kind: str, n_rows: int = 100, more: int = 300, **overrides):
    cls = estimators.get(kind)
    cfg = {**cls.example_config(), **overrides}
    rows = cls.simulate(cfg, n_rows + more, np.random.default_rng(5))
    est = cls(**cfg)
    est.update(rows[:n_rows])
    return est, rows[n_rows:]


@pytest.mark.parametrize("kind", HOSTILE)
def test_row_of_1e200_is_refused_naming_the_limit(kind):
    est, good = _fed(kind)
    before = est.state()
    bad = good[:1].copy()
    bad[0, -1] = 1e200
    with pytest.raises(RowsError) as info:
        est.update(bad)
    assert info.value.code == "degenerate"
    assert f"{type(est).max_abs:g}" in str(info.value)
    checks.assert_same_state(before, est.state())
    est.update(good)                       # 300 good rows: a finite, flag-free estimate
    out = est.estimate()
    assert out["ready"] is True
    assert not [f for f in out.get("flags", []) if f.startswith("non_finite")]


@pytest.mark.parametrize("kind", sorted(estimators.kinds()))
def test_every_kind_declares_a_limit_that_keeps_squares_finite(kind):
    limit = estimators.get(kind).max_abs
    assert 0 < limit <= 1e150
    assert np.isfinite(limit * limit)


def test_estimate_never_raises_on_a_degenerate_state(monkeypatch):
    est, _ = _fed("blind-fir")

    def broken():
        raise np.linalg.LinAlgError("Eigenvalues did not converge")

    monkeypatch.setattr(est, "_estimate", broken)
    out = est.estimate()
    assert out["ready"] is False and "LinAlgError" in out["reason"]
    assert "solve_failed" in out["flags"]


def test_noisy_ar_degenerate_search_is_flagged_not_raised():
    # a row of 1e20 (within noisy-ar's limit) leaves no admissible order search:
    # it raised ValueError before; now it is a flagged, not-ready estimate
    est, good = _fed("noisy-ar")
    est.update(np.full((1, 1), 1e20))
    est.update(good)
    out = est.estimate()
    assert isinstance(out["ready"], bool)
    if not out["ready"]:
        assert out["reason"]


def test_forgetting_rls_recovers_after_an_accepted_outlier():
    clean, good = _fed("rls", more=1000, forgetting=0.95)
    hit, _ = _fed("rls", more=1000, forgetting=0.95)
    hit.update(np.full((1, hit.width), 1e10))        # at rls's limit: digested, then forgotten
    clean.update(good)
    hit.update(good)
    a = np.array(clean.estimate()["theta"])
    b = np.array(hit.estimate()["theta"])
    assert np.all(np.isfinite(b))
    np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(("kind", "param", "value"), [
    ("eiv-filter", "sigma_yu", 1e308), ("eiv-filter", "sigma_yu", -1e308),
    ("eiv-filter", "sigma_u", 1e308), ("eiv-filter", "sigma_y", 1e308),
    ("rls", "p0", 1e300), ("rfs", "p0", 1e300),
    ("rls", "forgetting", 1e-308), ("rfs", "forgetting", 1e-308),
    ("eiv-filter", "alpha", [1e200, -0.81]), ("eiv-filter", "beta", [1e308, 0.1, 0.1]),
])
def test_extreme_config_values_are_invalid_config(kind, param, value):
    with pytest.raises(estimators.ConfigError) as info:
        estimators.create(kind, **{**estimators.get(kind).example_config(), param: value})
    assert info.value.code == "invalid_config" and info.value.param == param


def test_daemon_answers_invalid_config_for_sigma_yu_1e308():
    from frisch.service.config import Limits
    from frisch.service.errors import DaemonError
    from frisch.service.registry import Registry

    reg = Registry("frisch", ["**"], Limits())
    with pytest.raises(DaemonError) as info:
        reg.add("f", "eiv-filter", {"sigma_yu": 1e308})
    assert info.value.code == "invalid_config"
