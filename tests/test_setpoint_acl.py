"""Who may put a setpoint (INTERFACES.md "Setpoints"), with real Zenoh sessions on loopback.

The service's bus (``ftc_service.bus.Bus`` with ``on_setpoint``) listens with Zenoh user-password
authentication (``[zenoh] credentials_file``) and ``acl = "read_only"`` with one commander:

- a session that does not log in (or with a wrong password) cannot connect at all;
- the commander's put on ``ftc/uav1/setpoint`` reaches the service; its forged alert, status,
  queryable and liveliness token do not reach another ground station;
- a logged-in ground station that is not a commander: its setpoint is never delivered, nor
  anything else it writes into ``ftc/**``;
- control: with ``acl = "open"`` the non-commander's setpoint does get through (so the test can
  fail); and the configuration errors name their key.
"""
from __future__ import annotations

import json
import subprocess
import time

import pytest
import zenoh

from ftc_service.bus import Bus, BusError, Security, read_only_acl, zenoh_config
from harness import free_tcp_port, free_udp_port, py, wait_for

pytestmark = pytest.mark.e2e      # Zenoh sessions (tests/conftest.py)

USERS = {"gcs": "gcs-secret", "cmdr": "cmdr-secret"}


@pytest.fixture
def creds(tmp_path):
    f = tmp_path / "credentials.txt"
    f.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    f.chmod(0o600)
    pw = {}
    for u, p in USERS.items():
        pf = tmp_path / f"{u}.pw"
        pf.write_text(p + "\n")
        pf.chmod(0o600)
        pw[u] = str(pf)
    pf = tmp_path / "wrong.pw"
    pf.write_text("nope\n")
    pw["wrong"] = str(pf)
    return {"file": str(f), "pw": pw}


def login(ep: str, user: str = "", password_file: str = "", timeout: float = 10.0
          ) -> zenoh.Session:
    sec = Security(user=user, password_file=password_file)
    deadline = time.monotonic() + timeout
    while True:
        try:
            return zenoh.open(zenoh_config("client", connect=[ep], security=sec))
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def refused(ep: str, user: str = "", password_file: str = "") -> bool:
    try:
        zenoh.open(zenoh_config("client", connect=[ep], security=Security(
            user=user, password_file=password_file))).close()
    except zenoh.ZError:
        return True
    return False


class Watch:
    """A session subscribed to ftc/** (what another ground station sees)."""

    def __init__(self, s: zenoh.Session):
        self.s = s
        self.samples: list[tuple[str, str]] = []
        self.alive: list[str] = []
        self.subs = [s.declare_subscriber("ftc/**", lambda x: self.samples.append(
            (str(x.key_expr), x.payload.to_string()))),
            s.liveliness().declare_subscriber("ftc/**", lambda x: self.alive.append(
                str(x.key_expr)), history=True)]


def _bus(ep: str, creds, acl: str, commanders=("cmdr",)) -> tuple[Bus, list[bytes]]:
    got: list[bytes] = []
    sec = Security(acl=acl, credentials_file=creds["file"],
                   commanders=tuple(commanders) if acl == "read_only" else ())
    return Bus("uav1", listen=[ep], security=sec, on_setpoint=got.append).open(), got


def test_only_a_commander_may_put_a_setpoint(creds):
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    bus, got = _bus(ep, creds, "read_only")
    sessions: list[zenoh.Session] = []
    try:
        assert refused(ep)                                          # no login
        assert refused(ep, "cmdr", creds["pw"]["wrong"])            # wrong password
        watcher = login(ep, "gcs", creds["pw"]["gcs"])
        sessions.append(watcher)
        w = Watch(watcher)
        wait_for(lambda: "ftc/uav1/alive" in w.alive, 10, what="bus liveliness")
        gcs = login(ep, "gcs", creds["pw"]["gcs"])
        cmdr = login(ep, "cmdr", creds["pw"]["cmdr"])
        sessions += [gcs, cmdr]
        time.sleep(0.3)
        for _ in range(5):
            gcs.put("ftc/uav1/setpoint", json.dumps({"heading_deg": 66}))
            time.sleep(0.02)
        cmdr.put("ftc/uav1/setpoint", json.dumps({"heading_deg": 30}))
        wait_for(lambda: got, 5, what="the commander's setpoint")
        # the commander may do nothing else of the service's
        ents: list[zenoh.Queryable | zenoh.LivelinessToken] = [
            cmdr.declare_queryable("ftc/uav1/state", lambda q: q.reply(
                "ftc/uav1/state", json.dumps({"forged": True}))),
            cmdr.liveliness().declare_token("ftc/uav9/alive")]
        for who in (cmdr, gcs):
            who.put("ftc/uav1/alert", json.dumps({"event": "fault_detected", "forged": True}))
            who.put("ftc/uav1/status", json.dumps({"forged": True}))
        time.sleep(0.8)
        assert [json.loads(b) for b in got] == [{"heading_deg": 30}], got
        assert not any("forged" in p for _, p in w.samples), w.samples
        assert "ftc/uav9/alive" not in w.alive
        replies = [r.ok.payload.to_string() for r in watcher.get("ftc/uav1/state", timeout=3.0)
                   if r.ok is not None]
        assert replies and not any("forged" in r for r in replies)
        for x in ents:
            x.undeclare()
    finally:
        for s in sessions:
            s.close()
        bus.close()


def test_open_acl_lets_anyone_put_a_setpoint_control(creds):
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    bus, got = _bus(ep, creds, "open")
    gcs = None
    try:
        gcs = login(ep, "gcs", creds["pw"]["gcs"])
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:      # until the subscription is matched
            gcs.put("ftc/uav1/setpoint", json.dumps({"roll_deg": 10}))
            time.sleep(0.1)
        assert got and json.loads(got[0]) == {"roll_deg": 10}
    finally:
        if gcs is not None:
            gcs.close()
        bus.close()


def test_acl_block_and_config_errors(creds, write_toml):
    """The ACL names the non-commanders; bad commander settings fail with their key."""
    acl = read_only_acl("ftc", ["cmdr"], ["gcs", "cmdr"])
    subj = {s["id"]: s["usernames"] for s in acl["subjects"]}
    assert subj == {"commanders": ["cmdr"], "readers": ["gcs"]}
    assert read_only_acl("ftc")["subjects"] == [{"id": "any-remote"}]      # unchanged default
    with pytest.raises(BusError, match="zenoh.commanders"):
        Security(acl="read_only", credentials_file=creds["file"],
                 commanders=("nobody",)).check()
    bad = write_toml("cmd.toml", '[zenoh]\ncommanders = ["cmdr"]\n')
    r = subprocess.run(py("-m", "ftc_service", "--config", bad, "--mavlink",
                          f"udpin:127.0.0.1:{free_udp_port()}", "--duration", "1"),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "zenoh.commanders" in r.stderr, r.stderr
