"""Shared plotting helpers: lazy matplotlib (Agg), exact-size figures, series from history.

Nothing here imports matplotlib at module import time, so ``frisch`` and the
daemon work without the ``plot`` extra; :func:`require_matplotlib` raises
:class:`PlotUnavailable` with the install hint when it is missing.

A *session body* is what ``Client.get(keyexpr, history=N)`` returns per name:
``{"name", "kind", "estimate", ["history": [{"time", "estimate"}, ...]],
["config"]}``. :class:`Series` turns one into arrays against an x axis.
Client-side, a body may also carry ``"role": "total"``: draw this session as
the total simplex (see :func:`frisch.clients.plot.draw_simplex`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

INSTALL_HINT = ("plotting needs matplotlib, an optional extra: pip install 'frisch-eiv[plot]' "
                "(or pip install matplotlib)")

# Noise-variance keys, in the order a truth vector lists them after the parameters
# (RFS paper eq. 51: theta = [a1 a2 b1 b2 sigma_y sigma_u]).
NOISE_KEYS = ("sigma_y", "sigma_u", "sigma_e", "sigma_w", "sigma_x", "lambda", "noise",
              "sigma_1", "sigma_2", "var_u", "var_y")
# Keys drawn next to a main key (frisch.clients.view.MAIN_KEYS) of the same family.
COMPANION_KEYS = {"h1": ("h2",), "u_hat": ("y_hat",)}
BODY_KEYS = ("name", "kind", "estimate", "history", "config")

# A colour cycle that prints and reads well (tab10 without the greys).
COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#bcbd22", "#17becf")


class PlotUnavailable(RuntimeError):
    """matplotlib is not installed (``pip install 'frisch-eiv[plot]'``)."""


class PlotError(ValueError):
    """The sessions cannot be drawn as asked (bad option, or nothing to draw)."""


class NothingToDraw(PlotError):
    """The estimates hold nothing the view can draw (yet): not an option error."""


def require_matplotlib() -> tuple[Any, Any]:
    """``(Figure, FigureCanvasAgg)``, imported lazily; :class:`PlotUnavailable` if missing."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PlotUnavailable(INSTALL_HINT) from exc
    return Figure, FigureCanvasAgg


def new_figure(size: tuple[int, int], dpi: float) -> Any:
    """A figure of exactly ``size`` pixels at ``dpi`` on an Agg canvas (no pyplot state)."""
    figure_cls, canvas_cls = require_matplotlib()
    w, h = size
    fig = figure_cls(figsize=(w / dpi, h / dpi), dpi=dpi, layout="constrained")
    canvas_cls(fig)
    return fig


def save(fig: Any, out: str | Path | IO[bytes], dpi: float) -> None:
    """PNG at the figure's own size (no tight bbox, which would change the pixel size)."""
    fig.savefig(out, format="png", dpi=dpi)


def parse_size(text: str) -> tuple[int, int]:
    """``"800x600"`` -> ``(800, 600)``."""
    w, sep, h = text.lower().partition("x")
    try:
        size = (int(w), int(h))
    except ValueError:
        size = (0, 0)
    if not sep or not (16 <= size[0] <= 10_000 and 16 <= size[1] <= 10_000):
        raise ValueError(f"--size expects WIDTHxHEIGHT in pixels (16..10000), got {text!r}")
    return size


# ------------------------------------------------------------------ values
def as_array(value: Any) -> np.ndarray | None:
    """A numeric estimate value as a float array (None, bools and strings -> None)."""
    if value is None or isinstance(value, (bool, str, dict)):
        return None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return arr


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and \
        math.isfinite(float(value))


def param_labels(key: str, d: int, config: dict[str, Any] | None = None,
                 est: dict[str, Any] | None = None) -> list[str]:
    """Names of the components of ``key``: a1.. b1.. for theta when na/nb are known."""
    cfg = {**(config or {}), **{k: v for k, v in (est or {}).items() if k in ("na", "nb")}}
    na, nb = cfg.get("na"), cfg.get("nb")
    if key == "theta" and isinstance(na, int) and isinstance(nb, int) and na + nb == d:
        return [f"a{i + 1}" for i in range(na)] + [f"b{i + 1}" for i in range(nb)]
    if key in ("center", "lower", "upper"):
        return [f"α{i + 1}" for i in range(d)]
    return [f"{key}[{i}]" for i in range(d)] if d > 1 else [key]


@dataclasses.dataclass
class Series:
    """One session's recent estimates (history + the current one) against an x axis."""

    name: str
    kind: str
    estimates: list[dict[str, Any]]
    x: np.ndarray
    xlabel: str
    config: dict[str, Any]
    role: str = ""

    def by_samples(self) -> Series:
        """The same estimates against the sample count (to share an axis with others)."""
        x = np.array([float(_samples(e)) for e in self.estimates])
        return dataclasses.replace(self, x=x, xlabel="samples")

    @property
    def latest(self) -> dict[str, Any]:
        return self.estimates[-1]

    def values(self, key: str) -> np.ndarray:
        """``(len(x), d)`` floats for ``key``, NaN where an estimate lacks it."""
        arrays = [as_array(e.get(key)) for e in self.estimates]
        shapes = [a.shape for a in arrays if a is not None]
        if not shapes:
            return np.full((len(self.estimates), 0), np.nan)
        shape = max(set(shapes), key=shapes.count)
        d = int(np.prod(shape)) if shape else 1
        out = np.full((len(self.estimates), d), np.nan)
        for i, a in enumerate(arrays):
            if a is not None and a.shape == shape:
                out[i] = a.reshape(-1)
        return out

    def has(self, key: str) -> bool:
        return any(as_array(e.get(key)) is not None for e in self.estimates)


def series_of(body: dict[str, Any]) -> Series:
    """History entries plus the current estimate (when newer), against windows or samples."""
    ests: list[dict[str, Any]] = [h["estimate"] for h in body.get("history") or []
                                  if isinstance(h, dict) and isinstance(h.get("estimate"), dict)]
    current = body.get("estimate")
    if isinstance(current, dict) and (not ests or
                                      _samples(current) > _samples(ests[-1])):
        ests.append(current)
    if not ests:
        raise PlotError(f"session {body.get('name')!r} has no estimate to draw")
    if all(is_number(e.get("windows")) for e in ests) and ests[-1].get("windows"):
        x = np.array([float(e["windows"]) for e in ests])
        xlabel = "iteration k (windows)"
    else:
        x = np.array([float(_samples(e)) for e in ests])
        xlabel = "samples"
    return Series(name=str(body.get("name", "")), kind=str(body.get("kind", "")),
                  estimates=ests, x=x, xlabel=xlabel, config=dict(body.get("config") or {}),
                  role=str(body.get("role") or ""))


def _samples(est: dict[str, Any]) -> int:
    value = est.get("samples", est.get("stream_samples", 0))
    return int(value) if is_number(value) else 0


# ------------------------------------------------------------------ truth
def truth_for(truth: Any, key: str, d: int,
              series: Series | Sequence[Series] | None = None) -> np.ndarray | None:
    """The true value of ``key`` (d components) from ``--truth``, or None.

    ``truth`` is a list (the main parameter vector; extra entries are the noise
    variances in :data:`NOISE_KEYS` order among those the session has) or a dict
    ``{key: value}``.
    """
    if truth is None:
        return None
    if isinstance(truth, dict):
        arr = as_array(truth.get(key))
        return arr.reshape(-1) if arr is not None and arr.size == d else None
    arr = as_array(truth)
    if arr is None:
        return None
    arr = arr.reshape(-1)
    if key in NOISE_KEYS:
        group = [series] if isinstance(series, Series) else list(series or [])
        present = [k for k in NOISE_KEYS if any(s.has(k) for s in group)]
        n_main = arr.size - len(present)
        if key in present and n_main >= 0:
            i = n_main + present.index(key)
            return arr[i:i + 1] if i < arr.size and d == 1 else None
        return None
    if arr.size >= d:
        return arr[:d]
    return None


def log_axis(ax: Any, series: Sequence[Series]) -> None:
    """Log-scale the x axis (iterations spanning decades, as in BBRF Fig. 3-4)."""
    lo = min((float(np.nanmin(s.x[s.x > 0])) for s in series if (s.x > 0).any()), default=1.0)
    ax.set_xscale("log")
    ax.set_xlim(left=lo)


def common_axis(series: Sequence[Series]) -> list[Series]:
    """Put every series on the sample axis unless they already share one."""
    if len({s.xlabel for s in series}) <= 1:
        return list(series)
    return [s.by_samples() for s in series]


def label_of(series: Series, multi: bool) -> str:
    return f"{series.name} ({series.kind})" if multi else series.kind


def colour(i: int) -> str:
    return COLOURS[i % len(COLOURS)]


def check_bodies(bodies: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    if not bodies:
        raise PlotError("no session to draw")
    return sorted(bodies, key=lambda b: str(b.get("name", "")))
