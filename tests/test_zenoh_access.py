"""A secured Zenoh deployment, with real sessions on loopback: the service listens on TLS only,
with a certificate from a CA made here (openssl CLI), and ``[zenoh] acl = "read_only"``.

- a ground station (client) that trusts the CA connects over TLS and gets status, alerts and the
  state reply; one without the CA, with another CA, or over plain TCP cannot connect;
- a ground station cannot publish into ``ftc/**``: its forged alert, status, queryable and
  liveliness token never reach another ground station through the service, and the service's
  state reply is the service's own; with ``acl = "open"`` the same forged alert does get through
  (so the test could fail).
"""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from ftc_service.bus import Bus, Security, zenoh_config
from harness import Proc, free_tcp_port, free_udp_port, processes, py, wait_for

pytestmark = pytest.mark.e2e      # processes, sockets, Zenoh (tests/conftest.py)


def make_ca(d: Path, name: str) -> tuple[Path, Path]:
    key, pem = d / f"{name}.key", d / f"{name}.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt",
                    "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", str(key), "-out",
                    str(pem), "-days", "2", "-subj", f"/CN={name}", "-addext",
                    "basicConstraints=critical,CA:TRUE", "-addext",
                    "keyUsage=critical,keyCertSign,cRLSign"],
                   check=True, capture_output=True, timeout=30)
    return pem, key


def make_server_cert(d: Path, ca: tuple[Path, Path], cn: str = "localhost") -> tuple[Path, Path]:
    key, csr, pem, ext = d / "server.key", d / "server.csr", d / "server.pem", d / "ext.cnf"
    subprocess.run(["openssl", "req", "-newkey", "ec", "-pkeyopt",
                    "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", str(key), "-out",
                    str(csr), "-subj", f"/CN={cn}"], check=True, capture_output=True, timeout=30)
    ext.write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                   "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n")
    subprocess.run(["openssl", "x509", "-req", "-in", str(csr), "-CA", str(ca[0]), "-CAkey",
                    str(ca[1]), "-CAcreateserial", "-out", str(pem), "-days", "2", "-extfile",
                    str(ext)], check=True, capture_output=True, timeout=30)
    key.chmod(0o600)
    return pem, key


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    ca = make_ca(d, "ftc-test-ca")
    rogue = make_ca(d, "rogue-ca")
    cert, key = make_server_cert(d, ca)
    return {"ca": ca[0], "rogue": rogue[0], "cert": cert, "key": key}


def client(ep: str, ca: Path | None = None) -> zenoh.Session:
    return zenoh.open(zenoh_config("client", connect=[ep],
                                   security=Security(tls_root_ca=str(ca) if ca else "")))


def open_client(ep: str, ca: Path | None, timeout: float = 20.0) -> zenoh.Session:
    """Connect, retrying while the listener comes up (bounded)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return client(ep, ca)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


class Ground:
    """A ground-station session subscribed to ftc/** (samples and liveliness)."""

    def __init__(self, ep: str, ca: Path):
        self.s = open_client(ep, ca)
        self.samples: list[tuple[str, str]] = []
        self.alive: list[str] = []
        self.subs = [
            self.s.declare_subscriber("ftc/**", lambda x: self.samples.append(
                (str(x.key_expr), x.payload.to_string()))),
            self.s.liveliness().declare_subscriber("ftc/**", lambda x: self.alive.append(
                str(x.key_expr)), history=True),
        ]

    def keys(self) -> list[str]:
        return [k for k, _ in list(self.samples)]

    def payloads(self, key: str) -> list[str]:
        return [p for k, p in list(self.samples) if k == key]

    def close(self):
        for x in self.subs:
            try:
                x.undeclare()
            except Exception:
                pass
        self.s.close()


def forge(gs: zenoh.Session) -> list:
    """Everything a hostile ground station might try in ftc/**."""
    fake_alert = json.dumps({"event": "fault_detected", "vehicle": "uav1", "t": 0.0, "seq": 999,
                             "actuator": "rudder", "kind": "stuck", "forged": True})
    ents = [gs.declare_queryable("ftc/uav1/state", lambda q: q.reply(
        "ftc/uav1/state", json.dumps({"forged": True}))),
        gs.liveliness().declare_token("ftc/uav9/alive")]
    for _ in range(5):
        gs.put("ftc/uav1/alert", fake_alert)
        gs.put("ftc/uav1/status", json.dumps({"vehicle": "uav1", "forged": True}))
        gs.delete("ftc/uav1/status")
        time.sleep(0.05)
    return ents


def test_tls_listener_and_read_only_acl_with_the_real_service(tmp_path, write_toml, pki):
    port = free_tcp_port()
    ep = f"tls/127.0.0.1:{port}"
    secure = (f'[zenoh]\nlisten = ["{ep}"]\ntls_certificate = "{pki["cert"]}"\n'
              f'tls_private_key = "{pki["key"]}"\ntls_root_ca = "{pki["ca"]}"\n'
              'acl = "read_only"\n')
    cfg = write_toml("secure.toml", secure)
    # (the service's too: in lockstep the link is found lost after 3 s of the vehicle's
    # silence, so "no alert" below is about the forgery, not a simulator a loaded machine
    # stalled; Supervisor.loss_timeout_s)
    svc_cfg = cfg
    udp = free_udp_port()
    good = hostile = None
    with processes() as procs:
        try:
            svc = Proc(py("-m", "ftc_service", "--config", svc_cfg, "--mavlink",
                          f"udpin:127.0.0.1:{udp}", "--vehicle", "uav1", "--lockstep"),
                       tmp_path / "service.log")
            procs.append(svc)
            good = Ground(ep, pki["ca"])
            wait_for(lambda: "ftc/uav1/alive" in good.alive, 20, what="service liveliness")
            procs.append(Proc(py("-m", "sim_bridge", "--mavlink", f"udpout:127.0.0.1:{udp}",
                                 "--lockstep", "--duration", "3600", "--seed", "1"),
                              tmp_path / "sim.log"))
            wait_for(lambda: good.payloads("ftc/uav1/status"), 30, what="status over TLS")
            st = json.loads(good.payloads("ftc/uav1/status")[-1])
            assert st["vehicle"] == "uav1" and st["mode"] == "nominal"

            # no CA (the public web roots), another CA, plain TCP: no session
            for ca, e in ((None, ep), (pki["rogue"], ep), (None, f"tcp/127.0.0.1:{port}")):
                with pytest.raises(zenoh.ZError):
                    client(e, ca).close()

            # the monitor, configured with the CA, shows the status over TLS
            mon = Proc(py("-m", "ftc_monitor.monitor", "--config", str(cfg), "--zenoh-connect",
                          ep, "--json", "--duration", "60"), tmp_path / "monitor.log")
            procs.append(mon)
            wait_for(lambda: '"mode"' in mon.log(), 30, what="monitor status over TLS")

            # a hostile ground station, with the CA (an insider), tries to write into ftc/**
            hostile = open_client(ep, pki["ca"])
            n_before = len(good.samples)
            ents = forge(hostile)
            time.sleep(0.5)
            got = good.samples[n_before:]
            assert got, "no traffic at all after the forgery attempt"
            assert all("forged" not in p for _, p in got), [x for x in got if "forged" in x[1]]
            assert not good.payloads("ftc/uav1/alert")
            assert "ftc/uav9/alive" not in good.alive
            replies = [json.loads(r.ok.payload.to_string())
                       for r in good.s.get("ftc/uav1/state", timeout=3.0) if r.ok is not None]
            assert replies and all("forged" not in r for r in replies), replies
            assert replies[0]["vehicle"] == "uav1" and replies[0]["alerts"] == []
            for x in ents:
                x.undeclare()
            assert "access control read_only" in svc.log()
        finally:
            for s in (good, hostile):
                if s is not None:
                    s.close()


def test_open_acl_lets_the_forged_alert_through_control(tmp_path, pki):
    """The same forgery against an in-process service bus with ``acl = "open"`` (TLS on) reaches
    the other ground station: the read-only ACL, not the topology, is what stopped it."""
    port = free_tcp_port()
    ep = f"tls/127.0.0.1:{port}"
    sec = Security(tls_certificate=str(pki["cert"]), tls_private_key=str(pki["key"]),
                   acl="open")
    bus = Bus("uav1", listen=[ep], security=sec).open()
    good = hostile = None
    try:
        good = Ground(ep, pki["ca"])
        hostile = open_client(ep, pki["ca"])
        wait_for(lambda: "ftc/uav1/alive" in good.alive, 10, what="bus liveliness")
        time.sleep(0.3)
        ents = forge(hostile)
        wait_for(lambda: any("forged" in p for p in good.payloads("ftc/uav1/alert")), 5,
                 what="forged alert through an open bus")
        for x in ents:
            x.undeclare()
    finally:
        for s in (good, hostile):
            if s is not None:
                s.close()
        bus.close()


def test_tls_config_errors_name_the_key(write_toml):
    cfg = write_toml("bad.toml", f'[zenoh]\nlisten = ["tls/127.0.0.1:{free_tcp_port()}"]\n')
    r = subprocess.run(py("-m", "ftc_service", "--config", cfg, "--mavlink",
                          f"udpin:127.0.0.1:{free_udp_port()}", "--duration", "1"),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "zenoh.tls_certificate" in r.stderr, r.stderr
    cfg = write_toml("bad.toml", '[zenoh]\ntls_certificate = "/nonexistent/c.pem"\n'
                     'tls_private_key = "/nonexistent/k.pem"\n')
    r = subprocess.run(py("-m", "ftc_service", "--config", cfg, "--mavlink",
                          f"udpin:127.0.0.1:{free_udp_port()}", "--zenoh-listen",
                          f"tcp/127.0.0.1:{free_tcp_port()}", "--duration", "1"),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "zenoh.tls_certificate" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
