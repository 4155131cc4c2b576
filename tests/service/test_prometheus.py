"""Metrics through prometheus_client: IPv4 and IPv6, process metrics, latency histograms,
ingest figures, the build info line, and estimate gauges with a bounded cardinality."""

from __future__ import annotations

import contextlib
import io
import socket
import time
import urllib.request

import numpy as np
import pytest
from prometheus_client.parser import text_string_to_metric_families

import frisch
from frisch import estimators, wire
from frisch.service import Daemon, DaemonConfig, logs
from tests.e2e_support import connect_client, endpoint, free_port

KIND = "noisy-ar"


def families(text: str) -> dict[str, object]:
    return {f.name: f for f in text_string_to_metric_families(text)}


def samples(text: str) -> dict[str, float]:
    out = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            labels = ",".join(f'{k}="{v}"' for k, v in sorted(s.labels.items()))
            out[s.name + (f"{{{labels}}}" if labels else "")] = s.value
    return out


def scrape(url: str) -> str:
    with urllib.request.urlopen(url, timeout=5) as resp:
        assert resp.status == 200
        return resp.read().decode()


def has_ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_STREAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not has_ipv6_loopback(), reason="no IPv6 loopback on this machine")
def test_metrics_on_ipv6_loopback() -> None:
    port = free_port()
    d = Daemon(DaemonConfig(id="p-v6", listen=[], metrics=f"[::1]:{port}")).start()
    try:
        text = scrape(f"http://[::1]:{port}/metrics")
        assert samples(text)['frisch_info{daemon="p-v6",mode="peer",prefix="frisch"}'] == 1
    finally:
        d.stop()


def test_metrics_on_ipv4_with_process_histograms_ingest_and_build_info() -> None:
    ep, mport = endpoint(free_port()), free_port()
    with contextlib.ExitStack() as stack:
        d = Daemon(DaemonConfig(id="p-v4", listen=[ep], metrics=f"127.0.0.1:{mport}",
                                publish_interval=0.02)).start()
        stack.callback(d.stop)
        c = connect_client(ep)
        stack.callback(c.close)
        c.create("p/a", KIND, n=2)
        rows = estimators.get(KIND).simulate({"n": 2}, 300, np.random.default_rng(1))
        c.feed("p/a", rows, batch=50)
        c.get("p/**")
        st = c.status()[0]
        text = scrape(f"http://127.0.0.1:{mport}/metrics")
    fam = families(text)
    val = samples(text)
    # process metrics (prometheus_client's ProcessCollector)
    assert val["process_resident_memory_bytes"] > 1e6
    assert val["process_cpu_seconds_total"] > 0
    # histograms: query latency by channel, ingest pass latency
    assert fam["frisch_query_seconds"].type == "histogram"
    assert val['frisch_query_seconds_count{channel="create"}'] == 1
    assert val['frisch_query_seconds_count{channel="estimate"}'] >= 1
    assert val['frisch_query_seconds_count{channel="stats"}'] >= 1
    assert val['frisch_query_seconds_bucket{channel="create",le="+Inf"}'] == 1
    assert fam["frisch_ingest_pass_seconds"].type == "histogram"
    assert val["frisch_ingest_pass_seconds_count"] >= 1
    assert val["frisch_ingest_pass_seconds_sum"] > 0
    # the ingest figures of the status
    assert val["frisch_ingest_passes_total"] >= val["frisch_ingest_pass_seconds_count"] - 1
    assert "frisch_ingest_pending_messages" in val and "frisch_ingest_pending_bytes" in val
    assert "frisch_ingest_backpressure_waits_total" in val
    assert val["frisch_ingest_busy_seconds_total"] > 0
    assert fam["frisch_ingest_run_messages"].type == "counter"      # monotonic, not a gauge
    # the heap trims (glibc): counted, a counter
    assert fam["frisch_memory_trims"].type == "counter"
    assert val["frisch_memory_trims_total"] >= st["memory"]["trims"] >= 0   # read later
    # who answered the @estimate queries (the inbox): every one counted once
    assert st["queries"]["inline_queries"] is True
    answered = val["frisch_queries_inline_total"] + val["frisch_queries_threaded_total"]
    assert answered == val['frisch_query_seconds_count{channel="estimate"}'] >= 1
    # version and zenoh id, in the status and in the info line
    assert st["version"] == frisch.__version__ and len(st["zenoh_id"]) >= 16
    build = [k for k in val if k.startswith("frisch_build_info{")]
    assert len(build) == 1
    assert f'version="{frisch.__version__}"' in build[0]
    assert f'zenoh_id="{st["zenoh_id"]}"' in build[0]
    assert f'wire="{wire.VERSION}"' in build[0]
    # today's names are all still there
    for name in ("frisch_sessions", "frisch_samples_total", "frisch_messages_total",
                 "frisch_uptime_seconds", "frisch_state_bytes", "frisch_queries_per_second",
                 "frisch_publication_lag_seconds", "frisch_publish_cycle_seconds"):
        assert name in val, name
    assert val["frisch_samples_total"] == 300


def test_each_daemon_has_its_own_registry() -> None:
    a = Daemon(DaemonConfig(id="p-a", listen=[]))
    b = Daemon(DaemonConfig(id="p-b", listen=[]))
    a.registry.counters["samples"] = 7
    va, vb = samples(a.metrics.prometheus()), samples(b.metrics.prometheus())
    assert va["frisch_samples_total"] == 7 and vb["frisch_samples_total"] == 0
    assert 'frisch_info{daemon="p-a",mode="peer",prefix="frisch"}' in va
    assert not any("p-a" in k for k in vb)


def fed_daemon(**cfg) -> Daemon:
    """A daemon without network, sessions fed through its ingest worker's pass."""
    d = Daemon(DaemonConfig(id="p-est", listen=[], **cfg))
    rng = np.random.default_rng(3)
    for name in ("plant/a", "plant/b", "other/c"):
        d.registry.add(name, "frisch", {"n": 3})
        rows = estimators.get("frisch").simulate({"n": 3}, 200, rng)
        d.ingest.process([(wire.channel_key("frisch", name, "samples"),
                           wire.encode_samples(rows))])
    return d


def test_estimate_gauges_of_the_opted_in_sessions_only() -> None:
    d = fed_daemon(metrics_estimates="plant/**")
    val = samples(d.metrics.prometheus())
    est = d.registry.get("plant/a").current_estimate()
    got = {k: v for k, v in val.items() if k.startswith("frisch_estimate{")}
    assert got and not any('session="other/c"' in k for k in got)
    # scalars with index="", vector components with their index
    assert got['frisch_estimate{index="",key="samples",session="plant/a"}'] == est["samples"]
    vec = next(k for k, v in est.items() if isinstance(v, list) and v
               and isinstance(v[0], float))
    for i, x in enumerate(est[vec]):
        assert got[f'frisch_estimate{{index="{i}",key="{vec}",session="plant/a"}}'] == \
            pytest.approx(x, nan_ok=True)
    assert val["frisch_estimate_series"] == len(got)
    assert val["frisch_estimate_series_dropped"] == 0
    # without the flag: no estimate series at all
    assert not any(k.startswith("frisch_estimate")
                   for k in samples(fed_daemon().metrics.prometheus()))


def test_estimate_gauges_read_the_cached_reply_without_solving(monkeypatch) -> None:
    d = fed_daemon(metrics_estimates="plant/a")
    first = samples(d.metrics.prometheus())       # builds and caches the reply once
    sess = d.registry.get("plant/a")

    def boom(*_a):
        raise AssertionError("solved on the scrape path")

    sess.estimator.estimate = boom                # a solve now would fail the scrape
    monkeypatch.setattr(type(sess), "current_estimate", boom)
    again = samples(d.metrics.prometheus())
    assert {k: v for k, v in again.items() if k.startswith("frisch_estimate{")} == \
        {k: v for k, v in first.items() if k.startswith("frisch_estimate{")}


def test_estimate_series_are_bounded_by_the_limit() -> None:
    buf = io.StringIO()
    with contextlib.ExitStack() as stack:
        stack.callback(logs.set_stream, logs.set_stream(buf))
        d = fed_daemon(metrics_estimates="**", metrics_estimates_limit=30)
        text = d.metrics.prometheus()
        d.metrics.prometheus()
    val = samples(text)
    exported = [k for k in val if k.startswith("frisch_estimate{")]
    assert 0 < len(exported) <= 30
    assert val["frisch_estimate_series"] == len(exported)
    assert val["frisch_estimate_series_dropped"] > 0
    assert val["frisch_estimate_series_dropped_total"] == val["frisch_estimate_series_dropped"]
    # whole sessions are left out, never half of one
    names = {k.split('session="')[1].split('"')[0] for k in exported}
    assert len(names) < 3
    assert "event=metrics_estimates_limit" in buf.getvalue()
    assert "code=limit_exceeded" in buf.getvalue()
    assert d.metrics.status()["metrics"]["estimate_series_dropped"] > 0


def test_metrics_estimates_config_is_validated() -> None:
    from frisch.service.config import ConfigError

    for bad in ({"metrics_estimates": "a/@x"}, {"metrics_estimates": "/a"},
                {"metrics_estimates_limit": 0}, {"metrics_estimates_limit": "5"}):
        with pytest.raises(ConfigError, match="metrics_estimates"):
            DaemonConfig(id="p-bad", listen=[], **bad).validate()


def test_frischd_flags_reach_the_config() -> None:
    from frisch.service.main import build_parser, config_from_args

    args = build_parser().parse_args(["--metrics", "[::1]:9464", "--metrics-estimates",
                                      "plant-a/**", "--metrics-estimates-limit", "500"])
    cfg = config_from_args(args)
    cfg.validate()
    assert (cfg.metrics, cfg.metrics_estimates, cfg.metrics_estimates_limit) == \
        ("[::1]:9464", "plant-a/**", 500)


def test_live_estimate_gauges_follow_publications() -> None:
    ep, mport = endpoint(free_port()), free_port()
    with contextlib.ExitStack() as stack:
        d = Daemon(DaemonConfig(id="p-live", listen=[ep], metrics=f"127.0.0.1:{mport}",
                                metrics_estimates="live/**", publish_interval=0.02)).start()
        stack.callback(d.stop)
        c = connect_client(ep)
        stack.callback(c.close)
        c.create("live/x", KIND, n=2)
        rows = estimators.get(KIND).simulate({"n": 2}, 400, np.random.default_rng(2))
        c.feed("live/x", rows, batch=100)
        deadline = time.monotonic() + 10
        while True:
            val = samples(scrape(f"http://127.0.0.1:{mport}/metrics"))
            key = 'frisch_estimate{index="",key="samples",session="live/x"}'
            if val.get(key) == 400 or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        assert val[key] == 400
