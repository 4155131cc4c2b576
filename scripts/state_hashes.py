"""Hash the estimate, state and config schema of every kind.

Run it before and after a refactor and diff the two JSON files: a change that is
meant to keep behaviour must keep every hash::

    python scripts/state_hashes.py > before.json
"""

from __future__ import annotations

import hashlib
import json
import sys
from typing import Any

import numpy as np

from frisch import estimators


def canon(obj: Any) -> Any:
    """A JSON-able form that keeps every bit of floats and arrays."""
    if isinstance(obj, np.ndarray):
        return {"dtype": str(obj.dtype), "shape": list(obj.shape), "hex": obj.tobytes().hex()}
    if isinstance(obj, dict):
        return {str(k): canon(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, (list, tuple)):
        return [canon(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return canon(obj.item())
    if isinstance(obj, float):
        return repr(obj)
    return obj


def digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(canon(obj), sort_keys=True).encode()).hexdigest()[:16]


def main() -> None:
    out = {}
    for kind, info in sorted(estimators.kinds().items()):
        cls = estimators.get(kind)
        cfg = cls.example_config()
        est = estimators.create(kind, **cfg)
        rows = cls.simulate(cfg, 400, np.random.default_rng(7))
        for i in range(0, len(rows), 37):
            est.update(rows[i:i + 37])
        out[kind] = {"schema": digest(info), "estimate": digest(est.estimate()),
                     "state": digest(est.state())}
    json.dump(out, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
