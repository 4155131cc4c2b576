"""``frisch plot``: every kind gets a PNG of the requested pixel size that is not blank.

Estimates are produced in-process (``estimators.create(...).update(...).estimate()``)
with a history as the daemon keeps it (``{"time", "estimate"}`` per publication),
so these tests need no daemon; tests/test_plot_cli.py drives the CLI once
against a real one.
"""

from __future__ import annotations

import copy
import functools
import io
import json
import subprocess
import sys
from typing import Any

import matplotlib  # noqa: F401  (the plot extra: make test installs it, pip install '.[plot]')
import numpy as np
import pytest

from frisch import estimators
from frisch.clients import plot
from frisch.clients.plot import PlotError, PlotUnavailable, parse_size, series_of, truth_for

KINDS = sorted(estimators.kinds())
SIZE = (480, 360)
PAPER_ALPHA = [1.5, 1.2]                  # BBRF paper Sec. IV
RFS_TRUTH = [-1.5, 0.7, 1.0, 0.5, 4.0, 1.0]  # RFS paper eq. 51


def body_for(kind: str, config: dict[str, Any] | None = None, n_rows: int = 300,
             chunk: int = 150, seed: int = 3, history: bool = True) -> dict[str, Any]:
    """A session body as ``Client.get(name, history=N)`` returns it (a fresh copy)."""
    body = copy.deepcopy(_body(kind, json.dumps(config), n_rows, chunk, seed))
    if not history:
        del body["history"]
    return body


@functools.lru_cache(maxsize=64)
def _body(kind: str, config_json: str, n_rows: int, chunk: int, seed: int) -> dict[str, Any]:
    cls = estimators.get(kind)
    config = json.loads(config_json)
    cfg = dict(cls.example_config() if config is None else config)
    est = estimators.create(kind, **cfg)
    rows = cls.simulate(cfg, n_rows, np.random.default_rng(seed))
    hist = []
    for start in range(0, n_rows, chunk):
        est.update(rows[start:start + chunk])
        hist.append({"time": 1000.0 + start, "estimate": est.estimate()})
    return {"name": f"test/{kind}", "kind": kind, "estimate": copy.deepcopy(hist[-1]["estimate"]),
            "config": cfg, "history": hist}


def png_pixels(data: bytes) -> np.ndarray:
    """RGB(A) floats in [0, 1], shape (height, width, channels)."""
    import matplotlib.image as mpimg

    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    return mpimg.imread(io.BytesIO(data), format="png")


def png_size(data: bytes) -> tuple[int, int]:
    """Width and height from the IHDR chunk."""
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def assert_drawn(data: bytes, size: tuple[int, int] = SIZE) -> None:
    """Right pixel size, not blank, and something drawn in colour (not only axes and text)."""
    assert png_size(data) == size
    px = png_pixels(data)
    assert px.shape[:2] == (size[1], size[0])
    rgb = px[..., :3]
    assert rgb.var() > 1e-3, "blank image"
    chroma = rgb.max(axis=2) - rgb.min(axis=2)
    assert (chroma > 0.2).mean() > 0.002, "no coloured marks: nothing but axes was drawn"


def render(bodies: list[dict[str, Any]], **kw: Any) -> tuple[bytes, str]:
    buf = io.BytesIO()
    view = plot.render_png(bodies, buf, size=kw.pop("size", SIZE), **kw)
    return buf.getvalue(), view


# ------------------------------------------------------------------ every kind
@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_gets_a_picture(kind: str) -> None:
    data, view = render([body_for(kind)])
    assert view in plot.VIEWS
    assert_drawn(data)


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_without_history_gets_a_picture(kind: str) -> None:
    data, view = render([body_for(kind, history=False)])
    assert view != "series"            # one estimate is not a time series
    assert_drawn(data)


# ------------------------------------------------------------------ static kinds
@pytest.mark.parametrize("view", ["simplex", "bounds", "volumes"])
def test_bbrf_paper_views(view: str) -> None:
    bodies = [body_for("bbrf", n_rows=600, chunk=20),
              body_for("frisch", {"n": 3}, n_rows=600, chunk=20)]
    data, used = render(bodies, view=view, truth=PAPER_ALPHA)
    assert used == view
    assert_drawn(data)


def test_auto_view_of_static_kinds_is_the_simplex() -> None:
    for kind in ("frisch", "bbrf"):
        if kind in KINDS:
            assert render([body_for(kind)])[1] == "simplex"


def test_simplex_projection_for_n_above_3() -> None:
    body = body_for("frisch", {"n": 5})
    assert len(body["estimate"]["vertices"][0]) == 4
    data, _ = render([body], truth=[1.5, 1.2, 0.96, 0.768], dims=(1, 3))
    assert_drawn(data)
    with pytest.raises(PlotError, match="dims"):
        render([body], dims=(0, 4))


def test_simplex_figure_has_box_simplex_and_truth() -> None:
    fig = plot_figure([body_for("bbrf", n_rows=400, chunk=20),
                       body_for("frisch", {"n": 3})], truth=PAPER_ALPHA)
    labels = legend_texts(fig)
    assert any("solution box" in t for t in labels)
    assert any("window simplices" in t for t in labels)
    assert any("total simplex" in t for t in labels)
    assert "true parameters" in labels


def test_empty_solution_box_is_labelled() -> None:
    body = body_for("bbrf")
    est = dict(body["estimate"])
    lo, up = est["lower"], est["upper"]
    est.update(lower=[up[0] + 0.5, lo[1]], upper=[up[0], up[1]], empty=True)
    body["estimate"] = {**est, "samples": est["samples"] + 1}
    labels = legend_texts(plot_figure([body]))
    assert any("EMPTY" in t for t in labels)


# ------------------------------------------------------------------ dynamic kinds
def test_dynamic_kinds_overlaid_with_truth() -> None:
    dyn = [k for k in ("rls", "rafs", "rfs", "frisch-dynamic") if k in KINDS]
    if len(dyn) < 2:
        pytest.skip("dynamic kinds not registered")
    cfg = {"na": 2, "nb": 2}
    bodies = [body_for(k, cfg, n_rows=500, chunk=50) for k in dyn]
    data, view = render(bodies, truth=RFS_TRUTH)
    assert view == "series"
    assert_drawn(data)
    fig = plot_figure(bodies, truth=RFS_TRUTH)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles[:4] == ["a1", "a2", "b1", "b2"]
    assert "sigma_y" in titles and "sigma_u" in titles


def test_offline_session_is_a_horizontal_line() -> None:
    if "frisch-dynamic" not in KINDS or "rls" not in KINDS:
        pytest.skip("dynamic kinds not registered")
    cfg = {"na": 2, "nb": 2}
    offline = body_for("frisch-dynamic", cfg, n_rows=500, chunk=500)
    assert len(offline["history"]) == 1
    fig = plot_figure([offline, body_for("rls", cfg, n_rows=500, chunk=50)])
    assert any("500 samples" in t for t in legend_texts(fig))


def test_admissible_curve_with_chosen_point() -> None:
    if "frisch-dynamic" not in KINDS:
        pytest.skip("frisch-dynamic not registered")
    body = body_for("frisch-dynamic", {"na": 2, "nb": 2, "curve_points": 40}, n_rows=600,
                    chunk=100)
    assert "curve" in body["estimate"]
    data, view = render([body], truth={"sigma_y": 4.0, "sigma_u": 1.0})
    assert view == "curve"
    assert_drawn(data)
    labels = legend_texts(plot_figure([body], truth=RFS_TRUTH))
    assert any(t.startswith("chosen point") for t in labels)
    assert "true noise variances P*" in labels


def test_curve_view_without_curve_is_a_clear_error() -> None:
    with pytest.raises(PlotError, match="curve"):
        render([body_for("frisch" if "frisch" in KINDS else KINDS[0])], view="curve")


# ------------------------------------------------------------------ helpers, options
def test_pixel_size_follows_size_and_dpi() -> None:
    body = body_for("frisch" if "frisch" in KINDS else KINDS[0])
    for size, dpi in (((333, 257), 72.0), ((1200, 800), 150.0)):
        data, _ = render([body], size=size, dpi=dpi)
        assert png_size(data) == size


def test_parse_size() -> None:
    assert parse_size("800x600") == (800, 600)
    for bad in ("800", "axb", "0x10", "20000x10"):
        with pytest.raises(ValueError):
            parse_size(bad)


def test_truth_layout() -> None:
    body = body_for("rafs" if "rafs" in KINDS else KINDS[0], n_rows=200)
    s = series_of(body)
    if s.has("sigma_y"):
        assert truth_for(RFS_TRUTH, "theta", 4, s).tolist() == RFS_TRUTH[:4]
        assert truth_for(RFS_TRUTH, "sigma_y", 1, s).tolist() == [4.0]
        assert truth_for(RFS_TRUTH, "sigma_u", 1, s).tolist() == [1.0]
    assert truth_for({"theta": [1, 2]}, "theta", 2).tolist() == [1.0, 2.0]
    assert truth_for({"theta": [1, 2]}, "theta", 3) is None
    assert truth_for(None, "theta", 2) is None


def test_history_and_current_estimate_are_merged() -> None:
    body = body_for("frisch" if "frisch" in KINDS else KINDS[0], n_rows=200, chunk=50)
    body["history"] = body["history"][:-1]          # the daemon has not published the last
    s = series_of(body)
    assert len(s.estimates) == 4 and s.latest is body["estimate"]
    body["history"].append({"time": 0.0, "estimate": body["estimate"]})
    assert len(series_of(body).estimates) == 4      # the same estimate is not drawn twice


def test_not_ready_session_gets_a_status_panel() -> None:
    body = {"name": "w", "kind": "rfs", "estimate": {"kind": "rfs", "samples": 3,
                                                   "ready": False, "theta": None,
                                                   "reason": "waiting for 10 regressors"}}
    data, view = render([body])
    assert view == "status"
    assert png_size(data) == SIZE and png_pixels(data)[..., :3].var() > 1e-4
    with pytest.raises(PlotError):
        render([body], view="series")             # an explicit view says what is missing


def test_no_estimate_is_a_clear_error() -> None:
    with pytest.raises(PlotError):
        plot.render_png([], io.BytesIO())


def test_missing_matplotlib_gives_the_install_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    for mod in ("matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg"):
        monkeypatch.setitem(sys.modules, mod, None)
    with pytest.raises(PlotUnavailable, match=r"frisch-eiv\[plot\]"):
        plot.render_png([body_for("frisch" if "frisch" in KINDS else KINDS[0])], io.BytesIO())


def test_cli_and_daemon_do_not_import_matplotlib() -> None:
    code = ("import sys, frisch.clients.cli, frisch.service.daemon, frisch.service.main; "
            "frisch.clients.cli.build_parser(); "
            "assert 'matplotlib' not in sys.modules, 'matplotlib imported'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


# ------------------------------------------------------------------ figure helpers
def plot_figure(bodies: list[dict[str, Any]], **kw: Any) -> Any:
    from frisch.clients.plot import new_figure

    fig = new_figure(SIZE, 100.0)
    plot.draw(fig, bodies, **kw)
    return fig


def legend_texts(fig: Any) -> list[str]:
    legends = [ax.get_legend() for ax in fig.axes] + list(fig.legends)
    return [t.get_text() for leg in legends if leg is not None for t in leg.get_texts()]
