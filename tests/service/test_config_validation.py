"""A typed, validated daemon config: file, flags and ``--limit`` (issue 14, finding 5).

Every bad value is refused before the daemon starts, by ``frischd`` with exit
status 2 and one line ``frischd: ...`` naming the key (no traceback). The
in-process cases call ``main()``; a few run the real ``frischd`` process.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from frisch.service.config import ConfigError, DaemonConfig, Limits
from frisch.service.main import build_parser, config_from_args, main

ROOT = Path(__file__).resolve().parents[2]

# (test id, config file text, a word the error must name)
BAD_FILES = [
    ("history-string", '{"history": "100"}', "history"),
    ("history-float", '{"history": 5.5}', "history"),
    ("history-negative", '{"history": -1}', "history"),
    ("history-bool", '{"history": true}', "history"),
    ("history-over-max", '{"history": 20000}', "history"),
    ("publish-interval-string", '{"publish_interval": "0.1"}', "publish_interval"),
    ("publish-interval-nan", '{"publish_interval": NaN}', "publish_interval"),
    ("publish-interval-inf", '{"publish_interval": Infinity}', "publish_interval"),
    ("publish-interval-negative", '{"publish_interval": -1}', "publish_interval"),
    ("snapshot-interval-nan", '{"snapshot_interval": NaN}', "snapshot_interval"),
    ("switch-interval-string", '{"switch_interval": "fast"}', "switch_interval"),
    ("stacked-updates-zero", '{"stacked_updates": 0}', "stacked_updates"),
    ("stacked-updates-float", '{"stacked_updates": 2.5}', "stacked_updates"),
    ("stacked-updates-huge", '{"stacked_updates": 100000}', "stacked_updates"),
    ("limits-list", '{"limits": [1, 2]}', "limits"),
    ("limits-string", '{"limits": "max_sessions=3"}', "limits"),
    ("limit-string-value", '{"limits": {"max_sessions": "10"}}', "limits.max_sessions"),
    ("limit-nan", '{"limits": {"max_publish_rate": NaN}}', "limits.max_publish_rate"),
    ("limit-float-count", '{"limits": {"max_sessions": 2.5}}', "limits.max_sessions"),
    ("limit-zero", '{"limits": {"max_width": 0}}', "limits.max_width"),
    ("limit-unknown", '{"limits": {"max_everything": 1}}', "max_everything"),
    ("id-int", '{"id": 5}', "id"),
    ("id-wildcard", '{"id": "a/*"}', "id"),
    ("prefix-int", '{"prefix": 7}', "prefix"),
    ("prefix-wildcard", '{"prefix": "frisch/**"}', "prefix"),
    ("mode-unknown", '{"mode": "server"}', "mode"),
    ("mode-int", '{"mode": 1}', "mode"),
    ("owns-int", '{"owns": 5}', "owns"),
    ("owns-list-of-ints", '{"owns": [1, 2]}', "owns"),
    ("owns-with-channel", '{"owns": ["a/@samples"]}', "owns"),
    ("listen-int", '{"listen": 7447}', "listen"),
    ("connect-map", '{"connect": {"a": 1}}', "connect"),
    ("zenoh-list", '{"zenoh": ["mode"]}', "zenoh"),
    ("demo-string", '{"demo": "yes"}', "demo"),
    ("multicast-int", '{"multicast_scouting": 1}', "multicast_scouting"),
    ("inline-queries-string", '{"inline_queries": "yes"}', "inline_queries"),
    ("log-level-unknown", '{"log_level": "verbose"}', "log_level"),
    ("metrics-no-port", '{"metrics": "localhost"}', "metrics"),
    ("snapshot-missing-dir", '{"snapshot": "/nonexistent-frisch-dir/x/s.snapshot"}',
     "snapshot"),
    ("snapshot-is-a-directory", '{"snapshot": "/tmp"}', "snapshot"),
    ("snapshot-int", '{"snapshot": 1}', "snapshot"),
    ("unknown-key", '{"histroy": 100}', "histroy"),
    ("not-an-object", '[{"history": 100}]', "object"),
    ("not-json", '{"history": 100,', "JSON"),
    ("null-top-level", "null", "object"),
]

BAD_FLAGS = [
    ("limit-no-equals", ["--limit", "max_sessions"], "--limit"),
    ("limit-unknown", ["--limit", "max_bogus=1"], "max_bogus"),
    ("limit-not-a-number", ["--limit", "max_sessions=lots"], "max_sessions"),
    ("limit-float-count", ["--limit", "max_sessions=2.5"], "max_sessions"),
    ("limit-huge", ["--limit", "max_sessions=1e400"], "max_sessions"),
    ("limit-nan", ["--limit", "max_publish_rate=nan"], "max_publish_rate"),
    ("limit-negative", ["--limit", "max_width=-4"], "max_width"),
    ("limit-private", ["--limit", "_x=1"], "_x"),
    ("publish-interval-nan", ["--publish-interval", "nan"], "publish_interval"),
    ("publish-interval-inf", ["--publish-interval", "inf"], "publish_interval"),
    ("publish-interval-negative", ["--publish-interval", "-0.5"], "publish_interval"),
    ("snapshot-interval-nan", ["--snapshot-interval", "nan"], "snapshot_interval"),
    ("history-negative", ["--history", "-3"], "history"),
    ("malloc-trim-interval-negative", ["--malloc-trim-interval", "-1"], "malloc_trim_interval"),
    ("malloc-trim-interval-nan", ["--malloc-trim-interval", "nan"], "malloc_trim_interval"),
    ("snapshot-missing-dir", ["--snapshot", "/nonexistent-frisch-dir/s.snapshot"], "snapshot"),
    ("zenoh-no-equals", ["--zenoh", "mode"], "--zenoh"),
    ("owns-absolute", ["--owns", "/abs/**"], "owns"),
]


class _Accepted(Exception):
    pass


def _no_daemon(cfg):  # noqa: ARG001
    raise _Accepted("the config was accepted")


def run_main(capsys, argv: list[str]) -> tuple[int, str]:
    """``main()`` in process; a config that passes validation raises (never starts)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("frisch.service.main.Daemon", _no_daemon)
        try:
            rc = main(["--no-listen", *argv])
        except _Accepted:
            rc = None
    rc = rc
    err = capsys.readouterr().err
    return rc, err


@pytest.mark.parametrize("text,word", [(t, w) for _, t, w in BAD_FILES],
                         ids=[i for i, _, _ in BAD_FILES])
def test_bad_config_file_exits_2_naming_the_key(tmp_path, capsys, text, word) -> None:
    path = tmp_path / "frischd.json"
    path.write_text(text)
    rc, err = run_main(capsys, ["--config", str(path)])
    assert rc == 2, err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert line.startswith("frischd: "), err
    assert word in line, line


@pytest.mark.parametrize("argv,word", [(a, w) for _, a, w in BAD_FLAGS],
                         ids=[i for i, _, _ in BAD_FLAGS])
def test_bad_flag_exits_2_naming_the_key(capsys, argv, word) -> None:
    try:
        rc, err = run_main(capsys, argv)
    except SystemExit as exc:             # argparse's own refusals (type=int, ...) exit 2 too
        rc, err = int(exc.code or 0), capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    assert word in err.strip().splitlines()[-1], err


def test_owns_as_one_string_is_one_key_expression(tmp_path) -> None:
    """``"owns": "**"`` is ``["**"]`` (the old code read it character by character)."""
    path = tmp_path / "frischd.json"
    path.write_text(json.dumps({"owns": "plant-a/**", "listen": "tcp/127.0.0.1:0",
                                "connect": "tcp/127.0.0.1:1"}))
    cfg = config_from_args(build_parser().parse_args(["--config", str(path)]))
    cfg.validate()
    assert cfg.owns == ["plant-a/**"]
    assert cfg.listen == ["tcp/127.0.0.1:0"]
    assert cfg.connect == ["tcp/127.0.0.1:1"]


def test_good_values_are_kept_and_typed(tmp_path) -> None:
    path = tmp_path / "frischd.json"
    path.write_text(json.dumps({"history": 50.0, "publish_interval": 1,
                                "limits": {"max_sessions": 1e3, "max_publish_rate": 5},
                                "snapshot": str(tmp_path / "s.snapshot")}))
    cfg = config_from_args(build_parser().parse_args(
        ["--config", str(path), "--limit", "max_width=1e2", "--limit", "max_publish_rate=2.5"]))
    cfg.validate()
    assert cfg.history == 50 and type(cfg.history) is int
    assert cfg.limits.max_sessions == 1000 and type(cfg.limits.max_sessions) is int
    assert cfg.limits.max_width == 100 and type(cfg.limits.max_width) is int
    assert cfg.limits.max_publish_rate == 2.5
    assert cfg.publish_interval == 1


def test_programmatic_configs_are_validated_too() -> None:
    for bad in (DaemonConfig(history="100"), DaemonConfig(publish_interval=math.nan),  # type: ignore[arg-type]
                DaemonConfig(id=5), DaemonConfig(limits=Limits(max_sessions=math.inf)),  # type: ignore[arg-type]
                DaemonConfig(limits=[1])):  # type: ignore[arg-type]
        with pytest.raises(ConfigError):
            bad.validate()
    assert issubclass(ConfigError, ValueError)


@pytest.mark.parametrize("text,word", [
    ('{"history": "100"}', "history"),
    ('{"limits": [1]}', "limits"),
    ('{"publish_interval": NaN}', "publish_interval"),
    ('{"snapshot": "/nonexistent-frisch-dir/s.snapshot"}', "snapshot"),
], ids=["history-string", "limits-list", "publish-interval-nan", "snapshot-missing-dir"])
def test_frischd_process_exits_2_without_traceback(tmp_path, text, word) -> None:
    path = tmp_path / "frischd.json"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "frisch.service.main", "--no-listen",
                           "--config", str(path)], cwd=ROOT, capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("frischd: ") and word in proc.stderr
