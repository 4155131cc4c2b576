"""The covariance recursion (36c) of ``rls`` and ``rfs`` stays positive semi-definite.

Rounding can leave ``P`` with a negative eigenvalue after an extreme row; with
forgetting it then grows like ``lambda^-k`` and ``theta`` overflows. Whether it
happens depends on the BLAS kernel (``estimators/dynamic/_rls.py``), so these
tests make ``P`` indefinite by hand, by the amount rounding does, and need no
particular kernel to fail without ``psd_repaired``.
"""

from __future__ import annotations

import numpy as np
import pytest

from frisch import estimators
from frisch.estimators.dynamic._rls import PSD_EVERY, RLSCore, psd_repaired


def _indefinite(P: np.ndarray) -> np.ndarray:
    """``P`` with its smallest eigenvalue set to -1e-16 of its largest."""
    ev, vec = np.linalg.eigh(P)
    ev[0] = -1e-16 * ev[-1]
    return (vec * ev) @ vec.T


def test_psd_repaired_leaves_a_psd_matrix_alone_and_lifts_a_negative_eigenvalue():
    rng = np.random.default_rng(3)
    a = rng.standard_normal((4, 4))
    P = a @ a.T
    assert psd_repaired(P) is None
    assert psd_repaired(np.diag([1.0, 0.0])) is None            # semi-definite is fine
    assert psd_repaired(np.diag([1.0, np.nan])) is None         # not finite: flags say so
    fixed = psd_repaired(_indefinite(P))
    assert fixed is not None
    assert np.array_equal(fixed, fixed.T)
    ev = np.linalg.eigvalsh(fixed)
    assert ev[0] > 0.0
    assert ev[0] <= 4 * 4 * np.finfo(float).eps * ev[-1]        # lifted to rounding level only
    np.testing.assert_allclose(ev[1:], np.linalg.eigvalsh(P)[1:], rtol=1e-12)


def test_rls_core_recovers_from_an_indefinite_covariance():
    rng = np.random.default_rng(1)
    theta = np.array([0.5, -0.3])
    core = RLSCore(2, 0.95, 1.0)
    x = rng.standard_normal((200, 2))
    core.run(x, x @ theta)
    # indefinite along (1, 1); the next 400 rows excite only (1, -1), so forgetting
    # scales the negative eigenvalue up by 1/0.95 a row
    d, o = np.array([1.0, 1.0]) / np.sqrt(2), np.array([1.0, -1.0]) / np.sqrt(2)
    core.P = np.linalg.eigvalsh(core.P)[-1] * (np.outer(o, o) - 1e-16 * np.outer(d, d))
    x1 = np.outer(rng.standard_normal(400), o)
    x2 = rng.standard_normal((1000, 2))
    core.run(x1, x1 @ theta)                 # overflowed here before the repair
    core.run(x2, x2 @ theta)
    np.testing.assert_allclose(core.theta, theta, rtol=1e-9)
    assert np.linalg.eigvalsh(core.P)[0] > 0.0


@pytest.mark.parametrize("kind", ["rls", "rfs"])
def test_forgetting_kind_recovers_from_an_indefinite_covariance(kind):
    cls = estimators.get(kind)
    cfg = {**cls.example_config(), "forgetting": 0.95}
    rows = cls.simulate(cfg, 2400, np.random.default_rng(5))
    clean, hit = cls(**cfg), cls(**cfg)
    clean.update(rows[:400])
    hit.update(rows[:400])
    hit.core.P[...] = _indefinite(hit.core.P)
    for k in range(400, 2400, 100):          # overflowed (RuntimeWarning: error) before
        clean.update(rows[k:k + 100])
        hit.update(rows[k:k + 100])
    a, b = clean.estimate(), hit.estimate()
    assert b["ready"] is True
    np.testing.assert_allclose(b["theta"], a["theta"], rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("kind", ["rls", "rfs"])
def test_the_check_counts_rows_of_the_stream_not_of_a_batch(kind):
    cls = estimators.get(kind)
    cfg = {**cls.example_config(), "forgetting": 0.95}
    rows = cls.simulate(cfg, 3 * PSD_EVERY + 7, np.random.default_rng(2))
    whole, split = cls(**cfg), cls(**cfg)
    whole.update(rows[:PSD_EVERY + 3])
    split.update(rows[:PSD_EVERY + 3])
    whole.core.P[...] = split.core.P[...] = _indefinite(whole.core.P)
    whole.update(rows[PSD_EVERY + 3:])
    for k in range(PSD_EVERY + 3, len(rows), 5):
        split.update(rows[k:k + 5])
    assert np.array_equal(whole.core.P, split.core.P)
    assert np.array_equal(whole.estimate()["theta"], split.estimate()["theta"])
