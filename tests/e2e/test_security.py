"""Security: the zenoh configurations in docker/security/, run by a real frischd.

* user/password authentication + access control by username
  (docker/security/acl-usrpwd.json5): admin does everything, a sensor can only
  publish samples, a reader can only read estimates; wrong or missing
  credentials cannot connect;
* mutual TLS + access control by certificate common name
  (docker/security/mtls-acl.json5), with certificates made here by the
  ``openssl`` CLI in a temporary directory (no key is ever committed).

The daemon is the zenoh node the clients connect to, so its access control
applies to their links. Paths in the config files are rewritten to the test's
temporary directory; nothing else in them changes.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from frisch import estimators, wire
from frisch.clients.client import Client, FrischError
from tests.e2e_support import ROOT, free_port

SECURITY = ROOT / "docker" / "security"
KIND = "noisy-ar"


def install_config(name: str, tmp: Path) -> Path:
    """docker/security/<name> with /etc/frisch/ pointing into ``tmp``."""
    text = (SECURITY / name).read_text()
    assert "/etc/frisch/" in text
    out = tmp / name
    out.write_text(text.replace("/etc/frisch/", f"{tmp}/"))
    return out


@contextlib.contextmanager
def frischd(args: list[str], log: Path, connect: Any) -> Iterator[subprocess.Popen]:
    """A frischd subprocess; ``connect()`` must return a Client able to read its status."""
    daemon_id = f"sec-{os.getpid()}-{free_port()}"
    cmd = [sys.executable, "-m", "frisch.service.main", "--id", daemon_id, *args]
    with open(log, "w") as fh:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=fh, stderr=fh)
    try:
        deadline = time.monotonic() + 20
        while True:
            assert proc.poll() is None, f"frischd exited: {log.read_text()[-2000:]}"
            try:
                with connect() as c:
                    if c.request(wire.daemon_key("frisch", daemon_id, "status"), timeout=1.0):
                        break
            except (zenoh.ZError, FrischError):
                pass
            assert time.monotonic() < deadline, f"frischd not ready: {log.read_text()[-2000:]}"
            time.sleep(0.1)
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)


def rows(n: int, seed: int) -> np.ndarray:
    return estimators.get(KIND).simulate({"n": 2}, n, np.random.default_rng(seed))


def assert_cannot_connect(make) -> None:
    with pytest.raises(zenoh.ZError):
        c = make()
        c.close()


# ------------------------------------------------------------ user/password
def test_usrpwd_and_access_control(tmp_path) -> None:
    pw = {u: secrets.token_urlsafe(12) for u in ("admin", "sensor", "reader")}
    users = tmp_path / "users.txt"
    users.write_text("".join(f"{u}:{p}\n" for u, p in pw.items()))
    users.chmod(0o600)
    conf = install_config("acl-usrpwd.json5", tmp_path)
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"

    def as_user(user: str, password: str | None = None) -> Client:
        return Client(ep, timeout=2.0, zenoh_config={
            "transport/auth/usrpwd/user": user,
            "transport/auth/usrpwd/password": pw[user] if password is None else password})

    args = ["--listen", ep, "--zenoh-config", str(conf), "--publish-interval", "0.05"]
    with frischd(args, tmp_path / "frischd.log", lambda: as_user("admin")), \
            as_user("admin") as admin, as_user("sensor") as sensor, \
            as_user("reader") as reader:
        # admin: the whole lifecycle
        admin.create("site/flow", KIND, n=2)
        admin.create("site/temp", KIND, n=2)
        admin.feed("site/flow", rows(200, 1), batch=50)
        # sensor: may publish (and read its acknowledgements), nothing else
        sensor.feed("site/temp", rows(120, 2), batch=40)
        assert admin.stats("site/temp")["site/temp"]["samples"] == 120
        for op in (lambda c: c.create("site/new", KIND, n=2), lambda c: c.delete("site/flow"),
                   lambda c: c.reset("site/flow")):
            with pytest.raises(FrischError) as info:
                op(sensor)
            assert info.value.code in ("not_owned", "no_daemon")
        assert sensor.get("**") == {}
        # reader: estimates, status and liveliness; no lifecycle, no samples
        got = reader.get("site/**")
        assert set(got) == {"site/flow", "site/temp"}
        assert got["site/flow"]["estimate"] == admin.get("site/flow")["site/flow"]["estimate"]
        assert [s["sessions"] for s in reader.status()] == [2]
        assert len(reader.alive()) == 1
        seen: list[str] = []
        sub = reader.watch("site/**", lambda body: seen.append(body["name"]))
        time.sleep(0.2)
        admin.feed("site/flow", rows(50, 3), batch=50)
        deadline = time.monotonic() + 10
        while "site/flow" not in seen:
            assert time.monotonic() < deadline, "the reader saw no publication"
            time.sleep(0.01)
        sub.undeclare()
        for op in (lambda c: c.create("site/new", KIND, n=2), lambda c: c.delete("site/flow"),
                   lambda c: c.reset("site/temp")):
            with pytest.raises(FrischError) as info:
                op(reader)
            assert info.value.code == "not_owned"       # denied requests get no reply
            assert "access control" in info.value.message
        reader.feed("site/flow", rows(30, 4), batch=30, wait=False)
        assert reader.request(wire.daemon_key("frisch", "*", "snapshot")) == []
        assert reader.stats("**") == {}
        admin.feed("site/flow", rows(10, 5), batch=10)    # flush: the reader's rows never came
        stats = admin.stats("site/**")
        assert stats["site/flow"]["samples"] == 260 and stats["site/temp"]["samples"] == 120
        assert reader.pub_id not in stats["site/flow"]["stream"]["publishers"]
        assert sorted(admin.config("**")) == ["site/flow", "site/temp"]
        # wrong password, unknown user, no credentials: no link at all
        assert_cannot_connect(lambda: as_user("reader", "wrong-" + pw["reader"]))
        assert_cannot_connect(lambda: Client(ep, timeout=2.0, zenoh_config={
            "transport/auth/usrpwd/user": "mallory", "transport/auth/usrpwd/password": "x"}))
        assert_cannot_connect(lambda: Client(ep, timeout=2.0))
        admin.delete("site/temp")
        assert sorted(admin.config("**")) == ["site/flow"]


# ----------------------------------------------------------------- mutual TLS
def openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def make_pki(d: Path, ca: str, names: list[str], server: bool = True) -> None:
    """A CA ``ca`` and, for each name, a key (PKCS#8) and certificate signed by it."""
    openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", f"{ca}.ec.pem", cwd=d)
    openssl("pkcs8", "-topk8", "-nocrypt", "-in", f"{ca}.ec.pem", "-out", f"{ca}.key.pem", cwd=d)
    openssl("req", "-x509", "-new", "-key", f"{ca}.key.pem", "-sha256", "-days", "1",
            "-subj", f"/CN={ca}", "-out", f"{ca}.pem", cwd=d)
    (d / "server.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n"
                                  "extendedKeyUsage=serverAuth\n")
    (d / "client.ext").write_text("extendedKeyUsage=clientAuth\n")
    for name in names:
        openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out",
                f"{name}.ec.pem", cwd=d)
        openssl("pkcs8", "-topk8", "-nocrypt", "-in", f"{name}.ec.pem", "-out",
                f"{name}.key.pem", cwd=d)
        openssl("req", "-new", "-key", f"{name}.key.pem", "-subj", f"/CN={name}", "-out",
                f"{name}.csr", cwd=d)
        ext = "server.ext" if server and name == "server" else "client.ext"
        openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey",
                f"{ca}.key.pem", "-CAcreateserial", "-days", "1", "-sha256", "-extfile", ext,
                "-out", f"{name}.pem", cwd=d)


def test_mutual_tls_and_access_by_common_name(tmp_path) -> None:
    assert shutil.which("openssl"), "the openssl CLI makes the test certificates"
    tls = tmp_path / "tls"
    rogue = tmp_path / "rogue"
    tls.mkdir()
    rogue.mkdir()
    make_pki(tls, "ca", ["server", "admin", "reader"])
    make_pki(rogue, "rogue-ca", ["admin"], server=False)   # same CN, wrong CA
    conf = install_config("mtls-acl.json5", tmp_path)
    ep = f"tls/127.0.0.1:{free_port()}"

    def with_cert(d: Path | None, who: str | None, ca: Path = tls / "ca.pem") -> Client:
        extra: dict[str, Any] = {"transport/link/tls/root_ca_certificate": str(ca),
                                 "transport/link/tls/enable_mtls": True}
        if who is not None and d is not None:
            extra["transport/link/tls/connect_certificate"] = str(d / f"{who}.pem")
            extra["transport/link/tls/connect_private_key"] = str(d / f"{who}.key.pem")
        return Client(ep, timeout=2.0, zenoh_config=extra)

    args = ["--listen", ep, "--zenoh-config", str(conf)]
    with frischd(args, tmp_path / "frischd.log", lambda: with_cert(tls, "admin")), \
            with_cert(tls, "admin") as admin, with_cert(tls, "reader") as reader:
        admin.create("lab/a", KIND, n=2)
        admin.feed("lab/a", rows(150, 6), batch=50)
        got = reader.get("**")
        assert list(got) == ["lab/a"] and got["lab/a"]["estimate"]["samples"] == 150
        with pytest.raises(FrischError):
            reader.create("lab/b", KIND, n=2)
        with pytest.raises(FrischError):
            reader.delete("lab/a")
        reader.feed("lab/a", rows(20, 7), batch=20, wait=False)
        admin.feed("lab/a", rows(10, 8), batch=10)
        assert admin.stats("lab/a")["lab/a"]["samples"] == 160
        assert sorted(admin.config("**")) == ["lab/a"]
        # no client certificate, a certificate from another CA, or plain TCP: no link
        assert_cannot_connect(lambda: with_cert(None, None))
        assert_cannot_connect(lambda: with_cert(rogue, "admin"))
        assert_cannot_connect(lambda: Client(ep.replace("tls/", "tcp/"), timeout=2.0))
    for key in tmp_path.rglob("*.key.pem"):       # keys only ever lived in tmp_path
        assert key.is_relative_to(tmp_path)
