"""Streaming quantiles by the P^2 algorithm, for the robust BBRF intersection.

[P2] Jain and Chlamtac, "The P^2 algorithm for dynamic calculation of
     quantiles and histograms without storing observations", CACM 28(10), 1985.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Window bounds kept exactly before the P^2 markers take over (per stream).
P2_EXACT = 200


def _p2_init(n_streams: int) -> dict[str, Any]:
    return {
        "exact": np.zeros((n_streams, 0)),   # first P2_EXACT observations, then empty
        "q": np.zeros((n_streams, 5)),       # marker heights
        "pos": np.zeros((n_streams, 5)),     # marker positions (ranks, 1-based)
        "want": np.zeros((n_streams, 5)),    # desired marker positions
        "count": 0,
    }


def _p2_increments(p: float) -> list[float]:
    return [0.0, p / 2, p, (1 + p) / 2, 1.0]


def _p2_start(values: np.ndarray, p: float) -> tuple[list[float], list[float], list[float]]:
    """P^2 markers from an exact sample: order statistics at the desired ranks."""
    v = np.sort(values)
    count = v.shape[0]
    want = [1.0 + (count - 1) * d for d in _p2_increments(p)]
    pos = [float(min(max(round(w), 1), count)) for w in want]
    for i in (1, 2, 3):                      # positions must stay strictly increasing
        pos[i] = min(max(pos[i], pos[i - 1] + 1.0), count - (4 - i))
    q = [float(v[int(r) - 1]) for r in pos]
    return q, pos, want


def _p2_stream(q: list[float], pos: list[float], want: list[float], p: float,
               xs: list[float]) -> None:
    """Feed one stream's observations to its P^2 markers, in place [P2, Box 1]."""
    inc = _p2_increments(p)
    for x in xs:
        if x < q[0]:
            q[0] = x
            k = 0
        elif x < q[1]:
            k = 0
        elif x < q[2]:
            k = 1
        elif x < q[3]:
            k = 2
        else:
            k = 3
            if x > q[4]:
                q[4] = x
        for i in range(k + 1, 5):
            pos[i] += 1.0
        for i in range(5):
            want[i] += inc[i]
        for i in (1, 2, 3):
            d = want[i] - pos[i]
            if ((d >= 1.0 and pos[i + 1] - pos[i] > 1.0)
                    or (d <= -1.0 and pos[i - 1] - pos[i] < -1.0)):
                s = 1.0 if d > 0 else -1.0
                n_m, n_0, n_p = pos[i - 1], pos[i], pos[i + 1]
                q_m, q_0, q_p = q[i - 1], q[i], q[i + 1]
                parab = q_0 + s / (n_p - n_m) * ((n_0 - n_m + s) * (q_p - q_0) / (n_p - n_0)
                                                 + (n_p - n_0 - s) * (q_0 - q_m) / (n_0 - n_m))
                if q_m < parab < q_p:
                    q[i] = parab
                else:
                    j = i + int(s)
                    q[i] = q_0 + s * (q[j] - q_0) / (pos[j] - n_0)
                pos[i] = n_0 + s


def _p2_feed(sketch: dict[str, Any], probs: np.ndarray, obs: np.ndarray) -> dict[str, Any]:
    """Feed observations ``obs`` (T, S), one column per stream, to S quantile sketches.

    The first :data:`P2_EXACT` observations of every stream are kept and give
    exact quantiles; then each stream switches to the P^2 algorithm [P2]: five
    markers (heights, positions, desired positions) started from the exact
    order statistics, O(1) memory and time per observation. Deterministic:
    any split of the observation sequence gives the same sketch. Returns a new
    sketch; the input is not modified.
    """
    count = int(sketch["count"])
    t = obs.shape[0]
    out = {key: (val.copy() if isinstance(val, np.ndarray) else val)
           for key, val in sketch.items()}
    take = min(max(P2_EXACT - count, 0), t)
    if take:
        out["exact"] = np.hstack([sketch["exact"], obs[:take].T])
    count += take
    rest = obs[take:]
    if count == P2_EXACT and out["exact"].shape[1]:
        for s in range(obs.shape[1]):
            q, pos, want = _p2_start(out["exact"][s], float(probs[s]))
            out["q"][s], out["pos"][s], out["want"][s] = q, pos, want
        out["exact"] = np.zeros((obs.shape[1], 0))
    if rest.shape[0]:
        q_all, pos_all, want_all = out["q"].tolist(), out["pos"].tolist(), out["want"].tolist()
        for s, xs in enumerate(rest.T.tolist()):
            _p2_stream(q_all[s], pos_all[s], want_all[s], float(probs[s]), xs)
        out["q"], out["pos"], out["want"] = np.array(q_all), np.array(pos_all), np.array(want_all)
        count += rest.shape[0]
    out["count"] = count
    return out


def _p2_value(sketch: dict[str, Any], probs: np.ndarray) -> np.ndarray:
    """Current quantile estimates: exact while the exact buffer is in use, then P^2."""
    count = int(sketch["count"])
    if count > P2_EXACT or (count == P2_EXACT and sketch["exact"].shape[1] == 0):
        return sketch["q"][:, 2].copy()
    vals = sketch["exact"]
    return np.array([np.quantile(vals[s], probs[s]) for s in range(vals.shape[0])])
