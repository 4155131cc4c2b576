"""Metrics on the status key and the Prometheus endpoint; structured logs."""

from __future__ import annotations

import contextlib
import io
import re
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from prometheus_client.parser import text_string_to_metric_families

from frisch import estimators, wire
from frisch.service import Daemon, DaemonConfig, logs
from tests.e2e_support import connect_client, endpoint, free_port

KIND = "noisy-ar"


def parse_prometheus(text: str) -> dict[str, float]:
    """``{'name{labels}': value}`` (labels sorted) through prometheus_client's own parser,
    which refuses invalid exposition text; every sample has a HELP and a TYPE."""
    out: dict[str, float] = {}
    for fam in text_string_to_metric_families(text):
        assert fam.type in ("counter", "gauge", "histogram", "summary", "unknown")
        assert fam.type != "unknown", f"{fam.name} has no TYPE"
        assert fam.documentation, f"{fam.name} has no HELP"
        for s in fam.samples:
            labels = ",".join(f'{k}="{v}"' for k, v in sorted(s.labels.items()))
            out[s.name + (f"{{{labels}}}" if labels else "")] = s.value
    return out


def test_rates_are_counter_deltas(monkeypatch) -> None:
    d = Daemon(DaemonConfig(id="m-unit", listen=[]))
    m = d.metrics
    clock = [100.0]
    monkeypatch.setattr("frisch.service.metrics.time.monotonic", lambda: clock[0])
    m.reset_window()
    d.registry.counters.update(samples=5000, messages=50, queries=7, errors=2)
    clock[0] = 102.0
    m.tick()
    assert m.rates == {"messages_per_s": 25.0, "samples_per_s": 2500.0, "queries_per_s": 3.5,
                       "publications_per_s": 0.0, "errors_per_s": 1.0}
    clock[0] = 103.0
    m.tick()
    assert m.rates["samples_per_s"] == 0.0


def test_publication_lag_counts_unpublished_updates() -> None:
    d = Daemon(DaemonConfig(id="m-lag", listen=[]))
    sess = d.registry.add("a", KIND, {"n": 2})
    assert d.metrics.publication_lag() == 0.0
    sess.version, sess.published_version, sess.last_update = 3, 2, time.time() - 2.0
    assert 2.0 <= d.metrics.publication_lag() < 60.0
    sess.published_version = 3
    d.publisher.lag = 0.25
    assert d.metrics.publication_lag() == 0.25


def test_status_and_prometheus_endpoint(tmp_path) -> None:
    ep, mport = endpoint(free_port()), free_port()
    buf = io.StringIO()
    with contextlib.ExitStack() as stack:
        stack.callback(logs.set_stream, logs.set_stream(buf))
        d = Daemon(DaemonConfig(id="m-e2e", listen=[ep], metrics=f"127.0.0.1:{mport}",
                                snapshot=str(tmp_path / "m.snapshot"), snapshot_interval=0,
                                publish_interval=0.02)).start()
        stack.callback(d.stop)
        import gc

        from frisch.service.daemon import GC_YOUNG
        # what existed at start is out of the GC's scans; young collections are rarer
        assert gc.get_freeze_count() > 1000 and gc.get_threshold()[0] == GC_YOUNG
        c = connect_client(ep)
        stack.callback(c.close)
        c.create("m/a", KIND, n=2)
        c.create("m/b", KIND, n=2)
        rows = estimators.get(KIND).simulate({"n": 2}, 600, np.random.default_rng(5))
        c.feed("m/a", rows, batch=100)
        c.z.put(wire.channel_key("frisch", "m/b", "samples"), wire.encode_samples(np.ones((2, 3))))
        c.z.put(wire.channel_key("frisch", "m/b", "samples"), b"\xc1")
        deadline = time.monotonic() + 10
        while d.registry.counters["errors"] < 2:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        c.request(wire.daemon_key("frisch", "m-e2e", "snapshot"))
        d.metrics.tick()
        st = c.status()[0]
        m = st["metrics"]
        assert m["sessions"] == 2 and m["state_bytes"] == d.registry.state_bytes > 0
        assert set(m) >= {"samples_per_s", "queries_per_s", "messages_per_s", "errors_per_s",
                          "publication_lag_s", "publish_cycle_s"}
        assert m["publication_lag_s"] >= 0.0
        assert st["error_codes"] == {"bad_width": 1, "bad_payload": 1}
        assert st["snapshot"]["count"] == 1 and st["snapshot"]["age"] >= 0.0

        with urllib.request.urlopen(f"http://127.0.0.1:{mport}/metrics", timeout=5) as resp:
            assert resp.headers["Content-Type"].startswith("text/plain; version=0.0.4")
            values = parse_prometheus(resp.read().decode())
        assert values['frisch_info{daemon="m-e2e",mode="peer",prefix="frisch"}'] == 1
        assert values["frisch_sessions"] == 2
        assert values["frisch_samples_total"] == d.registry.counters["samples"] == 600
        assert values["frisch_messages_total"] == d.registry.counters["messages"] == 8
        assert values['frisch_errors_by_code_total{code="bad_width"}'] == 1
        assert values['frisch_errors_by_code_total{code="bad_payload"}'] == 1
        assert values["frisch_errors_total"] == 2
        assert values["frisch_snapshots_total"] == 1
        assert 0 <= values["frisch_snapshot_age_seconds"] < 600
        assert values["frisch_snapshot_bytes"] == st["snapshot"]["last_bytes"] > 0
        assert values["frisch_creates_total"] == 2
        for key in ("samples_per_second", "queries_per_second", "publication_lag_seconds"):
            assert values[f"frisch_{key}"] >= 0
        with pytest.raises(urllib.error.HTTPError) as info:
            urllib.request.urlopen(f"http://127.0.0.1:{mport}/other", timeout=5)
        assert info.value.code == 404

    # after stop the endpoint is gone
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(f"http://127.0.0.1:{mport}/metrics", timeout=2)
    # one structured line per event, with session and code
    lines = buf.getvalue().splitlines()
    assert any("event=bad_samples" in ln and "session=m/b" in ln and "code=bad_width" in ln
               for ln in lines)
    assert any("event=bad_samples" in ln and "code=bad_payload" in ln for ln in lines)
    assert any("event=session_created" in ln and "session=m/a" in ln for ln in lines)
    assert any("event=snapshot_written" in ln and "reason=request" in ln for ln in lines)
    assert any("event=snapshot_written" in ln and "reason=stop" in ln for ln in lines)
    assert any(f"event=metrics_listening address=127.0.0.1:{mport}" in ln for ln in lines)
    assert all(re.match(r"^ts=\d+\.\d{3} level=\w+ event=\w+", ln) for ln in lines)
