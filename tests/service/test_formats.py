"""Issue 13 without a network: JSON/CSV samples, source sessions, format=json, lifecycle
parameters (service/ingest.py, service/sources.py, service/queries.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from frisch import estimators, wire
from frisch.estimators.checks import assert_close
from frisch.service import Daemon, DaemonConfig, DaemonError
from frisch.service.ingest import TextPayload
from frisch.service.queries import int_param
from frisch.service.sources import Source, SourcePayload, split_source

KEY = "frisch/t/x/@samples"


def _daemon() -> Daemon:
    d = Daemon(DaemonConfig(listen=[], id="formats-test"))
    d.registry.add("t/x", "bbrf", {"n": 3, "m": 20})
    return d


def _rows(n: int, seed: int = 1) -> np.ndarray:
    return estimators.get("bbrf").simulate({"n": 3, "m": 20}, n, np.random.default_rng(seed))


def _text(data: bytes, encoding: str = "zenoh/bytes") -> TextPayload:
    p = TextPayload(data)
    p.encoding = encoding
    return p


def _csv(rows: np.ndarray) -> bytes:
    return "".join(",".join(repr(float(v)) for v in r) + "\n" for r in rows).encode()


def test_csv_and_json_samples_give_the_msgpack_estimate():
    rows = _rows(200)
    a, b = _daemon(), _daemon()
    a.ingest.process([(KEY, wire.encode_samples(rows[i:i + 20])) for i in range(0, 200, 20)])
    batch = []
    for i in range(0, 200, 20):
        chunk = rows[i:i + 20]
        if i % 40:
            batch.append((KEY, _text(_csv(chunk))))
        else:
            batch.append((KEY, _text(json.dumps({"rows": chunk.tolist()}).encode(),
                                     "application/json")))
    b.ingest.process(batch)
    sa, sb = a.registry.get("t/x"), b.registry.get("t/x")
    assert sb.stream["samples"] == 200 and sb.stream["errors"] == 0
    assert_close(sb.estimator.estimate(), sa.estimator.estimate())


def test_json_pub_seq_are_tracked_like_msgpack():
    d = _daemon()
    rows = _rows(10)
    d.ingest.process([(KEY, _text(json.dumps({"rows": rows[:5].tolist(), "pub": "s",
                                              "seq": 0}).encode())),
                      (KEY, _text(json.dumps({"rows": rows[:5].tolist(), "pub": "s",
                                              "seq": 0}).encode()))])
    st = d.registry.get("t/x").stream
    assert st["samples"] == 5 and st["duplicates"] == 5


def test_plain_bytes_in_process_are_sniffed_too():
    d = _daemon()
    d.ingest.process([(KEY, b"1,2,3\n4,5,6")])
    assert d.registry.get("t/x").stream["samples"] == 2


# (payload, zenoh encoding, expected code): every one leaves the session unchanged
BAD = [
    ("ragged CSV rows", b"1,2,3\n4,5", "zenoh/bytes", "bad_shape"),
    ("text in a number field", b"1.5,abc,2", "zenoh/bytes", "bad_shape"),
    ("an empty line between rows", b"1,2,3\n\n4,5,6", "zenoh/bytes", "bad_shape"),
    ("NaN written as text (CSV)", b"1,NaN,3", "zenoh/bytes", "non_finite"),
    ("Infinity written as text (CSV)", b"1,inf,3", "zenoh/bytes", "non_finite"),
    ("a huge number (CSV)", b"1,1e999,3", "zenoh/bytes", "non_finite"),
    ("a byte-order mark", b"\xef\xbb\xbf1,2,3", "zenoh/bytes", "bad_payload"),
    ("wrong width (CSV)", b"1,2", "zenoh/bytes", "bad_width"),
    ("wrong width (JSON)", b"[[1,2,3,4]]", "zenoh/bytes", "bad_width"),
    ("NaN written as text (JSON)", b"[1, NaN, 3]", "zenoh/bytes", "non_finite"),
    ("a huge number (JSON)", b"[1, 1e999, 3]", "zenoh/bytes", "non_finite"),
    ("a huge integer (JSON)", b"[1, " + b"9" * 400 + b", 3]", "zenoh/bytes", "non_finite"),
    ("ragged JSON rows", b"[[1,2,3],[4,5]]", "zenoh/bytes", "bad_shape"),
    ("a string in a JSON row", b'[[1,"2",3]]', "zenoh/bytes", "bad_shape"),
    ("a boolean in a JSON row", b"[[1,true,3]]", "zenoh/bytes", "bad_shape"),
    ("broken JSON", b"[[1,2,3]", "zenoh/bytes", "bad_payload"),
    ("a JSON object without rows", b'{"data": [1,2,3]}', "zenoh/bytes", "bad_payload"),
    ("an empty JSON list", b"[]", "zenoh/bytes", "empty_batch"),
    ("JSON of another version", b'{"v": 2, "rows": [[1,2,3]]}', "zenoh/bytes", "bad_version"),
    ("a negative seq in JSON", b'{"rows": [[1,2,3]], "pub": "p", "seq": -1}', "zenoh/bytes",
     "bad_payload"),
    ("blank CSV", b"  \n", "text/csv", "empty_batch"),
    ("a quoted CSV field", b'1,"2",3', "text/csv", "bad_shape"),
    ("a header line", b"a,b,c\n1,2,3", "text/csv", "bad_shape"),
    ("JSON tagged as JSON but a string", b'"1,2,3"', "application/json", "bad_payload"),
    ("not UTF-8 tagged as CSV", b"1,2,\xff", "text/csv", "bad_payload"),
    ("untagged binary that is not msgpack", b"\x07\x08", "zenoh/bytes", "bad_payload"),
]


@pytest.mark.parametrize(("what", "payload", "encoding", "code"), BAD, ids=[b[0] for b in BAD])
def test_bad_text_samples_get_their_code_and_change_nothing(what, payload, encoding, code):
    d = _daemon()
    d.ingest.process([(KEY, wire.encode_samples(_rows(30)))])
    sess = d.registry.get("t/x")
    before = (wire.encode(sess.estimator.state()), sess.version, sess.stream["samples"])
    d.ingest.process([(KEY, _text(payload, encoding))])
    assert sess.errors == {code: 1}, what
    assert (wire.encode(sess.estimator.state()), sess.version, sess.stream["samples"]) == before
    assert d.registry.error_codes == {code: 1}


def test_a_text_payload_over_the_limit_is_too_large():
    d = _daemon()
    d.ingest.limits.max_payload_bytes = 64
    d.ingest.process([(KEY, _text(_csv(_rows(10))))])
    assert d.registry.get("t/x").errors == {"too_large": 1}


def test_msgpack_errors_keep_their_codes():
    d = _daemon()
    d.ingest.process([(KEY, b""), (KEY, b"\xc1\xff"), (KEY, wire.encode([1, 2, 3]))])
    assert d.registry.get("t/x").errors == {"bad_payload": 3}


# ------------------------------------------------------------------ sources
def test_split_source_validates_the_session_keys():
    assert split_source({"n": 3}, "frisch") == ({"n": 3}, None)
    assert split_source({"source": "s/a"}, "frisch")[1] == {"source": "s/a",
                                                           "source_format": "json"}
    for cfg in ({"source": "**"}, {"source": "frisch/a/@samples"}, {"source": "frisch/a"},
                {"source": "a//b"}, {"source": 3}, {"source": ""},
                {"source": "s/a", "source_format": "xml"}, {"source_format": "csv"},
                {"source": "frisch/@daemon/x/status"}):
        with pytest.raises(DaemonError) as info:
            split_source(cfg, "frisch")
        assert info.value.code == "invalid_config", cfg


def _source_item(d: Daemon, keyexpr: str, payload: bytes) -> tuple[str, SourcePayload]:
    src = d.registry.sources._by_key[keyexpr]
    p = SourcePayload(payload)
    p.source = src
    return keyexpr, p


@pytest.mark.parametrize("fmt", ["json", "csv", "f64", "msgpack"])
def test_a_source_session_takes_every_format(fmt):
    rows = _rows(60)
    ref = _daemon()
    ref.ingest.process([(KEY, wire.encode_samples(rows))])
    d = Daemon(DaemonConfig(listen=[], id="formats-test"))
    d.registry.add("t/src", "bbrf", {"n": 3, "m": 20, "source": "sensors/a",
                                     "source_format": fmt})
    enc = {"json": lambda r: json.dumps(r.tolist()).encode(), "csv": _csv,
           "f64": lambda r: r.astype("<f8").tobytes(), "msgpack": wire.encode_samples}[fmt]
    d.ingest.process([_source_item(d, "sensors/a", enc(rows[i:i + 1])) for i in range(60)])
    sess = d.registry.get("t/src")
    assert sess.stream["samples"] == 60 and sess.errors == {}
    assert_close(sess.estimator.estimate(), ref.registry.get("t/x").estimator.estimate())


def test_one_source_feeds_several_sessions_and_a_bad_message_is_counted_per_session():
    d = Daemon(DaemonConfig(listen=[], id="formats-test"))
    for name in ("t/a", "t/b"):
        d.registry.add(name, "bbrf", {"n": 3, "m": 20, "source": "sensors/*"})
    d.registry.add("t/one", "noisy-ar", {**estimators.get("noisy-ar").example_config(),
                                         "source": "sensors/x", "source_format": "json"})
    assert len(d.registry.sources) == 2
    d.ingest.process([_source_item(d, "sensors/*", b"[1, 2, 3]"),
                      _source_item(d, "sensors/*", b"[1, 2]"),
                      _source_item(d, "sensors/x", b"0.5")])          # a bare number
    for name in ("t/a", "t/b"):
        s = d.registry.get(name)
        assert (s.stream["samples"], s.errors) == (1, {"bad_width": 1})
    assert d.registry.get("t/one").stream["samples"] == 1
    d.registry.remove("t/a")
    assert d.registry.sources._by_key["sensors/*"].names == ("t/b",)
    d.registry.remove("t/b")
    assert "sensors/*" not in d.registry.sources._by_key
    assert isinstance(d.registry.sources._by_key["sensors/x"], Source)


# ------------------------------------------------------------------ queries
class _Payload:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Query:
    def __init__(self, key: str, params: str = "", payload: bytes | None = None,
                 encoding: str | None = None) -> None:
        self.key_expr = key
        self.parameters = dict(p.split("=", 1) for p in params.split(";") if p)
        self.payload = None if payload is None else _Payload(payload)
        self.encoding = encoding
        self.replies: list[tuple[str, bytes, str]] = []
        self.errors: list[tuple[bytes, str]] = []

    def __enter__(self) -> _Query:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def reply(self, key: object, payload: object, *, encoding: object = None) -> None:
        data = payload.to_bytes() if hasattr(payload, "to_bytes") else payload
        self.replies.append((str(key), bytes(data), str(encoding)))

    def reply_err(self, payload: bytes, *, encoding: object = None) -> None:
        self.errors.append((bytes(payload), str(encoding)))


def _ask(handler, key, params="", payload=None, encoding=None) -> _Query:
    q = _Query(key, params, payload, encoding)
    handler(q)
    return q


def test_format_json_on_every_reply_and_error():
    d = _daemon()
    d.ingest.process([(KEY, wire.encode_samples(_rows(50)))])
    qs = d.queries
    q = _ask(qs.on_estimate, "frisch/t/**/@estimate")
    assert q.replies[0][2] == wire.MSGPACK_ENCODING
    packed = wire.decode(q.replies[0][1])
    q = _ask(qs.on_estimate, "frisch/t/**/@estimate", "format=json")
    assert q.replies[0][2] == wire.JSON_ENCODING
    assert json.loads(q.replies[0][1]) == json.loads(wire.encode_json(packed))
    for handler, key in ((qs.on_config, "frisch/t/x/@config"), (qs.on_stats, "frisch/**/@stats"),
                         (qs.on_status, "frisch/@daemon/formats-test/status")):
        q = _ask(handler, key, "format=json")
        assert q.replies and q.replies[0][2] == wire.JSON_ENCODING
        json.loads(q.replies[0][1])
    q = _ask(qs.on_estimate, "frisch/t/x/@estimate", "history=2;format=json")
    assert "history" in json.loads(q.replies[0][1])
    q = _ask(qs.on_reset, "frisch/nobody/@reset", "format=json")
    body, enc = q.errors[0]
    assert enc == wire.JSON_ENCODING and json.loads(body)["code"] == "unknown_session"
    q = _ask(qs.on_reset, "frisch/nobody/@reset")
    assert q.errors[0][1] == wire.MSGPACK_ENCODING
    assert wire.decode(q.errors[0][0])["code"] == "unknown_session"


@pytest.mark.parametrize("params", ["format=xml", "history=-1", "history=1.5", "history=x",
                                    "max_age=-1"])
def test_bad_parameters_are_bad_parameter(params):
    d = _daemon()
    q = _ask(d.queries.on_estimate, "frisch/t/x/@estimate", params)
    assert not q.replies and wire.decode(q.errors[0][0])["code"] == "bad_parameter"


def test_a_bad_format_creates_nothing():
    d = _daemon()
    q = _ask(d.queries.on_create, "frisch/t/y/@create", "kind=bbrf;n=3;format=xml")
    assert wire.decode(q.errors[0][0])["code"] == "bad_parameter" and "t/y" not in d.registry


def test_int_param():
    assert int_param({"history": "7"}, "history", 0) == 7
    for bad in ("-1", "1.5", "", "²"):
        if bad:
            with pytest.raises(DaemonError):
                int_param({"history": bad}, "history", 0)


def test_create_by_selector_parameters_and_by_json_payload():
    d = _daemon()
    qs = d.queries
    q = _ask(qs.on_create, "frisch/t/p/@create", "kind=bbrf;n=3;m=20;format=json")
    body = json.loads(q.replies[0][1])
    assert body["created"] is True and body["config"]["m"] == 20
    q = _ask(qs.on_create, "frisch/t/p/@create", "kind=bbrf;n=3;m=20;exist_ok=true")
    assert wire.decode(q.replies[0][1])["created"] is False
    q = _ask(qs.on_create, "frisch/t/j/@create", "",
             b'{"kind": "bbrf", "config": {"n": 3, "m": 30}}', "application/json")
    assert wire.decode(q.replies[0][1])["config"]["m"] == 30
    q = _ask(qs.on_create, "frisch/t/s/@create",
             "kind=bbrf;n=3;m=20;source=sensors/line-1/flow;source_format=csv")
    cfg = wire.decode(q.replies[0][1])["config"]
    assert (cfg["source"], cfg["source_format"]) == ("sensors/line-1/flow", "csv")
    assert d.registry.get("t/s").estimator.config.to_dict().get("source") is None
    q = _ask(qs.on_config, "frisch/t/s/@config", "format=json")
    assert json.loads(q.replies[0][1])["config"]["source"] == "sensors/line-1/flow"
    q = _ask(qs.on_create, "frisch/t/b/@create", "", b'{"kind": "bbrf", ', "application/json")
    assert wire.decode(q.errors[0][0])["code"] == "bad_payload"


@pytest.mark.parametrize(("params", "code"), [
    ("kind=nope;exist_ok=true", "unknown_kind"),
    ("kind=bbrf;n=1;exist_ok=true", "invalid_config"),
    ("kind=bbrf;colour=red;exist_ok=true", "invalid_config"),
    ("kind=bbrf;n=3;source=frisch/t/x/@samples;exist_ok=true", "invalid_config"),
    ("kind=bbrf;n=3;exist_ok=maybe", "bad_parameter"),
])
def test_exist_ok_on_an_existing_session_never_replies_internal(params, code):
    d = _daemon()
    q = _ask(d.queries.on_create, "frisch/t/x/@create", params)
    assert wire.decode(q.errors[0][0])["code"] == code
    assert "internal" not in d.registry.error_codes


def test_delete_and_reset_by_selector_with_json_replies():
    d = _daemon()
    q = _ask(d.queries.on_reset, "frisch/t/x/@reset", "format=json")
    assert json.loads(q.replies[0][1]) == {"v": 1, "name": "t/x", "reset": True}
    q = _ask(d.queries.on_delete, "frisch/t/x/@delete", "format=json")
    assert json.loads(q.replies[0][1])["deleted"] is True
