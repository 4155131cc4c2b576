"""scipy is imported lazily: a kind's ``preload`` covers every scipy module its update and
estimate paths import, so the daemon can import them at session creation instead of stalling
the ingest worker's first update (and a daemon of kinds that need none never loads scipy)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from frisch import estimators

CHILD = r"""
import importlib, json, sys
import numpy as np
from frisch import estimators
kind, path = sys.argv[1], sys.argv[2]
cls = estimators.get(kind)
rows = np.load(path)
at_import = sorted(m for m in sys.modules if m.startswith("scipy"))
for module in cls.preload:
    importlib.import_module(module)
before = {m for m in sys.modules if m.startswith("scipy")}
est = estimators.create(kind, **cls.example_config())
for i in range(0, rows.shape[0], 500):
    est.update(rows[i:i + 500])
    est.estimate()
estimators.from_state(est.state()).estimate()
after = {m for m in sys.modules if m.startswith("scipy")}
print(json.dumps({"at_import": at_import, "new": sorted(after - before)}))
"""


@pytest.mark.parametrize("kind", sorted(estimators.kinds()))
def test_preload_covers_the_hot_path(kind: str, tmp_path) -> None:
    cls = estimators.get(kind)
    path = tmp_path / "rows.npy"
    np.save(path, cls.simulate(cls.example_config(), 3000, np.random.default_rng(1)))
    run = subprocess.run([sys.executable, "-c", CHILD, kind, str(path)], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    got = json.loads(run.stdout)
    assert got["at_import"] == []                 # importing estimators loads no scipy
    assert got["new"] == [], f"{kind}: add to preload: {got['new'][:5]}"
    if not cls.preload:
        assert not any(m.startswith("scipy") for m in got["new"])
