"""The shipped ACL files give each role exactly its verbs (user/password and mTLS)."""

from __future__ import annotations

import secrets
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from tests.e2e.hostile.harness import (
    PREFIX,
    SECURITY,
    Frischd,
    free_port,
    get,
    open_session,
    pack,
    samples_raw,
    simulate,
    wait_for,
)


# ====================================================================== ACLs (finding 6)
@dataclass
class AclSetup:
    d: Frischd
    users: dict[str, str]

    def session(self, user: str) -> zenoh.Session:
        return open_session(self.d.endpoint, {"transport/auth/usrpwd/user": user,
                                              "transport/auth/usrpwd/password": self.users[user]})


@pytest.fixture(scope="module")
def acl(tmp_path_factory) -> Iterator[AclSetup]:
    tmp = tmp_path_factory.mktemp("acl")
    users = {u: secrets.token_urlsafe(12) for u in ("admin", "sensor", "reader")}
    (tmp / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in users.items()))
    (tmp / "users.txt").chmod(0o600)
    text = (SECURITY / "acl-usrpwd.json5").read_text().replace("/etc/frisch/", f"{tmp}/")
    conf = tmp / "acl.json5"
    conf.write_text(text)
    d = Frischd(tmp, "--zenoh-config", str(conf), "--publish-interval", "0.05",
                zconf={"transport/auth/usrpwd/user": "admin",
                       "transport/auth/usrpwd/password": users["admin"]}).connect()
    try:
        d.create("site/a", "noisy-ar", {"n": 2})
        d.feed("site/a", simulate("noisy-ar", {"n": 2}, 100, 8))
        yield AclSetup(d, users)
    finally:
        d.stop()


def _collect(z: zenoh.Session, key: str) -> tuple[Any, list[str]]:
    seen: list[str] = []
    sub = z.declare_subscriber(key, lambda s: seen.append(str(s.key_expr)))
    return sub, seen


def test_acl_reader_cannot_forge_an_estimate(acl: AclSetup) -> None:
    admin = acl.d.z
    assert admin is not None
    sub, seen = _collect(admin, f"{PREFIX}/**/@estimate")
    time.sleep(0.3)
    try:
        with acl.session("reader") as reader:
            time.sleep(0.3)
            for _ in range(5):
                reader.put(f"{PREFIX}/site/forged/@estimate", pack({"v": 1, "forged": True}))
            time.sleep(0.5)
    finally:
        sub.undeclare()
    assert f"{PREFIX}/site/forged/@estimate" not in seen


def test_acl_reader_cannot_declare_a_daemon_token(acl: AclSetup) -> None:
    admin = acl.d.z
    assert admin is not None
    with acl.session("reader") as reader:
        token = reader.liveliness().declare_token(f"{PREFIX}/@daemon/fake/alive")
        time.sleep(0.5)
        alive = [str(r.ok.key_expr) for r in admin.liveliness().get(
            f"{PREFIX}/@daemon/*/alive", timeout=2.0) if r.ok is not None]
        token.undeclare()
    assert f"{PREFIX}/@daemon/fake/alive" not in alive
    assert f"{PREFIX}/@daemon/{acl.d.id}/alive" in alive


def test_acl_sensor_cannot_subscribe_to_samples(acl: AclSetup) -> None:
    with acl.session("sensor") as sensor:
        sub, seen = _collect(sensor, f"{PREFIX}/**/@samples")
        time.sleep(0.5)
        acl.d.feed("site/a", simulate("noisy-ar", {"n": 2}, 20, 9), pub="adm",
                   seq=10_000 + int(time.time() * 1000) % 100_000)
        time.sleep(0.3)
        sub.undeclare()
    assert seen == []


def test_acl_sensor_cannot_put_stats(acl: AclSetup) -> None:
    admin = acl.d.z
    assert admin is not None
    sub, seen = _collect(admin, f"{PREFIX}/**/@stats")
    time.sleep(0.3)
    try:
        with acl.session("sensor") as sensor:
            time.sleep(0.3)
            for _ in range(5):
                sensor.put(f"{PREFIX}/site/a/@stats", pack({"v": 1, "samples": 10**9}))
            time.sleep(0.5)
    finally:
        sub.undeclare()
    assert seen == []


def test_acl_roles_keep_their_verbs(acl: AclSetup) -> None:
    """The fix takes nothing a role needs: a sensor feeds and reads its acknowledgements,
    a reader queries and watches estimates, sees the status and the daemon's token."""
    with acl.session("sensor") as sensor, acl.session("reader") as reader:
        before = acl.d.stats("site/a")["samples"]
        sensor.put(f"{PREFIX}/site/a/@samples",
                   samples_raw(simulate("noisy-ar", {"n": 2}, 10, 10), pub="sens", seq=0))
        wait_for(lambda: acl.d.stats("site/a")["samples"] == before + 10, 5.0, "sensor rows")
        ack = get(sensor, f"{PREFIX}/site/a/@stats")
        assert [r.code for r in ack] == ["ok"]
        assert get(sensor, f"{PREFIX}/site/a/@estimate", timeout=1.0) == []
        got = get(reader, f"{PREFIX}/site/**/@estimate")
        assert [r.code for r in got] == ["ok"]
        assert [r.code for r in get(reader, acl.d.status_key)] == ["ok"]
        alive = [r for r in reader.liveliness().get(f"{PREFIX}/@daemon/**/alive", timeout=2.0)
                 if r.ok is not None]
        assert len(alive) == 1
        sub, seen = _collect(reader, f"{PREFIX}/**/@estimate")
        time.sleep(0.3)
        acl.d.feed("site/a", simulate("noisy-ar", {"n": 2}, 10, 12), pub="adm2")
        wait_for(lambda: seen, 5.0, "a publication seen by the reader")
        sub.undeclare()
        assert get(reader, f"{PREFIX}/site/a/@reset", timeout=1.0) == []
        reader.put(f"{PREFIX}/site/a/@samples", samples_raw(np.ones((5, 1)), pub="rd", seq=0))
        time.sleep(0.3)
        assert "rd" not in acl.d.stats("site/a")["stream"]["publishers"]


# --------------------------------------------------------------- the same for mutual TLS
def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def _make_pki(d: Path, names: list[str]) -> None:
    """A CA and, per name, a PKCS#8 key and a certificate with that CN (test only)."""
    _openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", "ca.ec.pem", cwd=d)
    _openssl("pkcs8", "-topk8", "-nocrypt", "-in", "ca.ec.pem", "-out", "ca.key.pem", cwd=d)
    _openssl("req", "-x509", "-new", "-key", "ca.key.pem", "-sha256", "-days", "1",
             "-subj", "/CN=ca", "-out", "ca.pem", cwd=d)
    (d / "server.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n"
                                  "extendedKeyUsage=serverAuth\n")
    (d / "client.ext").write_text("extendedKeyUsage=clientAuth\n")
    for name in names:
        _openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out",
                 f"{name}.ec.pem", cwd=d)
        _openssl("pkcs8", "-topk8", "-nocrypt", "-in", f"{name}.ec.pem", "-out",
                 f"{name}.key.pem", cwd=d)
        _openssl("req", "-new", "-key", f"{name}.key.pem", "-subj", f"/CN={name}", "-out",
                 f"{name}.csr", cwd=d)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key.pem",
                 "-CAcreateserial", "-days", "1", "-sha256", "-extfile",
                 "server.ext" if name == "server" else "client.ext", "-out", f"{name}.pem",
                 cwd=d)


def test_acl_mtls_reader_cannot_forge_nor_declare(tmp_path) -> None:
    tls = tmp_path / "tls"
    tls.mkdir()
    _make_pki(tls, ["server", "admin", "reader"])
    text = (SECURITY / "mtls-acl.json5").read_text().replace("/etc/frisch/", f"{tmp_path}/")
    conf = tmp_path / "mtls.json5"
    conf.write_text(text)
    ep = f"tls/127.0.0.1:{free_port()}"

    def cert(who: str) -> dict[str, Any]:
        return {"transport/link/tls/root_ca_certificate": str(tls / "ca.pem"),
                "transport/link/tls/enable_mtls": True,
                "transport/link/tls/connect_certificate": str(tls / f"{who}.pem"),
                "transport/link/tls/connect_private_key": str(tls / f"{who}.key.pem")}

    d = Frischd(tmp_path, "--zenoh-config", str(conf), "--publish-interval", "0.05",
                listen=ep, zconf=cert("admin")).connect()
    try:
        assert d.z is not None
        d.create("lab/a", "noisy-ar", {"n": 2})
        sub, seen = _collect(d.z, f"{PREFIX}/**/@estimate")
        with open_session(ep, cert("reader")) as reader:
            time.sleep(0.3)
            token = reader.liveliness().declare_token(f"{PREFIX}/@daemon/fake/alive")
            for _ in range(5):
                reader.put(f"{PREFIX}/lab/forged/@estimate", pack({"v": 1, "forged": True}))
            got = get(reader, f"{PREFIX}/lab/**/@estimate")
            time.sleep(0.5)
            alive = [str(r.ok.key_expr) for r in d.z.liveliness().get(
                f"{PREFIX}/@daemon/*/alive", timeout=2.0) if r.ok is not None]
            token.undeclare()
        sub.undeclare()
        assert [r.code for r in got] == ["ok"]               # the reader still reads
        assert f"{PREFIX}/lab/forged/@estimate" not in seen
        assert f"{PREFIX}/@daemon/fake/alive" not in alive
        assert f"{PREFIX}/@daemon/{d.id}/alive" in alive
    finally:
        d.stop()



def test_acl_sensor_learns_the_daemons_subscriber(acl: AclSetup) -> None:
    """A sensor's publisher must see the daemon's samples subscriber (matching status):
    zenoh clients drop puts that match no subscriber they know of, so an ACL that keeps
    the daemon's declarations from a sensor loses its rows once the client's interest is
    answered (seen as a feed stuck at 80 of 120 rows under load)."""
    with acl.session("sensor") as sensor:
        pub = sensor.declare_publisher(f"{PREFIX}/site/a/@samples")
        try:
            wait_for(lambda: pub.matching_status.matching, 5.0,
                     "the sensor's publisher matching the daemon's subscriber")
        finally:
            pub.undeclare()
