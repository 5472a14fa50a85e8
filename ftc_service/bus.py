"""Zenoh side of the service: status, alerts, the ``state`` queryable and the ``alive`` token.

Key space (INTERFACES.md), ``<p>`` the key prefix (default ``ftc``), ``<id>`` the vehicle id:

- ``<p>/<id>/status``  JSON, periodic, congestion control DROP (a slow subscriber loses samples)
- ``<p>/<id>/alert``   JSON, one sample per event, reliable, congestion control BLOCK, high
  priority, in ``seq`` order
- ``<p>/<id>/state``   queryable: latest status + configuration summary + last N alerts
- ``<p>/<id>/alive``   liveliness token held while the service runs
- ``<p>/<id>/setpoint`` subscribed (with ``Bus(on_setpoint=...)``): each sample's payload bytes
  are handed to that callback on Zenoh's thread (the service passes them to its loop)

Nothing here runs on the tick path. :meth:`Bus.publish_alert` and :meth:`Bus.publish_status`
only hand the payload (a frozen record of ``records.py``, or a dict) to a dedicated publisher
thread (an O(1) queue append and an event set); the thread serialises it (``to_dict``: the loop
percentiles of a status are computed there, issue 13), encodes the JSON and makes the Zenoh
calls, so a stalled network or subscriber can delay only that thread. Alerts go through a
bounded but large FIFO drained by that single thread, so they leave in ``seq`` order and, with
BLOCK congestion control, are never dropped by Zenoh.

Open the session (:meth:`Bus.open`) in the process that uses it, after any fork; always
:meth:`Bus.close` it (processes with a live session and callback subscribers can hang at exit).

Security (config ``[zenoh]``, README "Security"): ``tls/HOST:PORT`` listeners use
``tls_certificate`` / ``tls_private_key``; sessions that connect to ``tls/`` endpoints verify the
peer with ``tls_root_ca``. ``acl = "read_only"`` installs a Zenoh ``access_control`` block on
the service's session: remote sessions may subscribe to and query ``<prefix>/**`` but every
put, delete, queryable or liveliness token they send into it is denied at ingress (the service's
own publications are local, so they are not affected).

Setpoints and commanders (INTERFACES.md "Setpoints"): ``credentials_file`` turns on Zenoh's
user-password authentication (a session that does not log in as one of its users cannot connect
at all); with ``acl = "read_only"`` the users named in ``commanders`` may put
``<prefix>/<id>/setpoint`` (and nothing else of the service's: status, alert, state, alive stay
denied to them), every other user keeps the read-only rules. Zenoh's access control evaluates
only deny rules when the default is allow, so the read-only rule is given to the non-commander
users by name (those of ``credentials_file``), not to "every remote".
"""
from __future__ import annotations

import collections
import dataclasses
import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import zenoh

from config.errors import FtcError

__all__ = ["Bus", "BusError", "Security", "zenoh_config", "check_endpoint", "json_default",
           "read_only_acl", "credential_users"]

log = logging.getLogger("ftc_service.bus")

ALERT_QUEUE_MAX = 100_000


class BusError(FtcError, RuntimeError):
    """The Zenoh session could not be opened (message names the flag or key)."""


def check_endpoint(ep: str) -> str:
    """Light syntax check of a Zenoh endpoint ``proto/address`` (e.g. ``tcp/127.0.0.1:7447``)."""
    proto, sep, addr = ep.partition("/")
    if not sep or not proto or not addr or any(c.isspace() for c in ep):
        raise ValueError(f"expected a Zenoh endpoint like tcp/127.0.0.1:7447, got {ep!r}")
    return ep


@dataclasses.dataclass(frozen=True)
class Security:
    """TLS files and access control of one session (config ``[zenoh]``; "" = not set)."""
    tls_certificate: str = ""
    tls_private_key: str = ""
    tls_root_ca: str = ""
    acl: str = "open"
    key_prefix: str = "ftc"
    credentials_file: str = ""          # usrpwd dictionary: sessions connecting must log in
    commanders: tuple[str, ...] = ()    # its users that may put <prefix>/<id>/setpoint
    user: str = ""                      # our own login (with password_file)
    password_file: str = ""

    @classmethod
    def from_config(cls, zc) -> Security:
        """From an ``config.ZenohConfig``."""
        return cls(zc.tls_certificate, zc.tls_private_key, zc.tls_root_ca, zc.acl, zc.key_prefix,
                   getattr(zc, "credentials_file", ""), tuple(getattr(zc, "commanders", ())),
                   getattr(zc, "user", ""), getattr(zc, "password_file", ""))

    def check(self, listen: Iterable[str] = (), connect: Iterable[str] = ()) -> None:
        """BusError naming the config key when a file is missing or a tls/ endpoint lacks one."""
        for name in ("tls_certificate", "tls_private_key", "tls_root_ca", "credentials_file",
                     "password_file"):
            path = getattr(self, name)
            if path and not os.path.isfile(path):
                raise BusError(f"config key zenoh.{name}: cannot read {path!r}")
        if self.credentials_file:
            users = credential_users(self.credentials_file)
            missing = [c for c in self.commanders if c not in users]
            if missing:
                raise BusError(f"config key zenoh.commanders: {missing} not users of "
                               f"zenoh.credentials_file {self.credentials_file!r}")
        if any(ep.startswith("tls/") for ep in listen) and not self.tls_certificate:
            raise BusError("config key zenoh.tls_certificate: a tls/ listen endpoint needs a "
                           "certificate and zenoh.tls_private_key")


def credential_users(path: str) -> list[str]:
    """The user names of a Zenoh usrpwd dictionary file (``user:password`` lines)."""
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except OSError as exc:
        raise BusError(f"config key zenoh.credentials_file: cannot read {path!r}: "
                       f"{exc.strerror}") from None
    users = [ln.split(":", 1)[0].strip() for ln in lines if ":" in ln and ln.strip()]
    if not users:
        raise BusError(f"config key zenoh.credentials_file: no 'user:password' line in {path!r}")
    return users


WRITES = ["put", "delete", "declare_queryable", "liveliness_token"]


def read_only_acl(key_prefix: str, commanders: Iterable[str] = (),
                  users: Iterable[str] = ()) -> dict:
    """Zenoh 1.x ``access_control`` block: remote sessions may subscribe to and query
    ``<key_prefix>/**`` but cannot put, delete, declare a queryable or a liveliness token in it.

    With ``commanders`` (user names; ``users`` every user of the credentials file): those may
    also put ``<key_prefix>/<id>/setpoint``; the others (``users`` minus ``commanders``, named:
    with authentication on no session is anonymous) keep the read-only rule (module docstring).
    """
    cmd = list(commanders)
    if cmd:
        readers = [u for u in users if u not in cmd]
        p = key_prefix
        rules = [{"id": "commander-writes", "permission": "deny", "flows": ["ingress"],
                  "messages": WRITES,
                  "key_exprs": [f"{p}/*/{leaf}" for leaf in ("status", "alert", "state",
                                                             "alive")]
                  + [p, f"{p}/*", f"{p}/*/*/*/**"]},         # all but <id>/setpoint
                 {"id": "commander-no-declare", "permission": "deny", "flows": ["ingress"],
                  "messages": ["delete", "declare_queryable", "liveliness_token"],
                  "key_exprs": [f"{p}/**"]}]
        subjects = [{"id": "commanders", "usernames": cmd}]
        policies = [{"rules": ["commander-writes", "commander-no-declare"],
                     "subjects": ["commanders"]}]
        if readers:
            rules.append({"id": "no-remote-writes", "permission": "deny", "flows": ["ingress"],
                          "messages": WRITES, "key_exprs": [f"{p}/**"]})
            subjects.append({"id": "readers", "usernames": readers})
            policies.append({"rules": ["no-remote-writes"], "subjects": ["readers"]})
        return {"enabled": True, "default_permission": "allow", "rules": rules,
                "subjects": subjects, "policies": policies}
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": [{
            "id": "no-remote-writes",
            "permission": "deny",
            "flows": ["ingress"],
            "messages": ["put", "delete", "declare_queryable", "liveliness_token"],
            "key_exprs": [f"{key_prefix}/**"],
        }],
        "subjects": [{"id": "any-remote"}],           # no attribute: matches every remote
        "policies": [{"rules": ["no-remote-writes"], "subjects": ["any-remote"]}],
    }


def zenoh_config(mode: str, listen: Iterable[str] = (), connect: Iterable[str] = (),
                 security: Security | None = None) -> zenoh.Config:
    """A Zenoh config: ``mode`` peer or client, explicit endpoints, multicast scouting off;
    TLS files and access control from ``security``."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if security is not None:
        tls = {"root_ca_certificate": security.tls_root_ca,
               "listen_certificate": security.tls_certificate,
               "listen_private_key": security.tls_private_key}
        for k, v in tls.items():
            if v:
                conf.insert_json5(f"transport/link/tls/{k}", json.dumps(os.path.abspath(v)))
        usrpwd: dict[str, str] = {}
        if security.credentials_file:
            usrpwd["dictionary_file"] = os.path.abspath(security.credentials_file)
        if security.user:
            usrpwd["user"] = security.user
            usrpwd["password"] = _read_password(security.password_file)
        if usrpwd:
            conf.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
        if security.acl == "read_only":
            users = (credential_users(security.credentials_file) if security.credentials_file
                     else [])
            conf.insert_json5("access_control", json.dumps(read_only_acl(
                security.key_prefix, security.commanders, users)))
    return conf


def _read_password(path: str) -> str:
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.readline().rstrip("\r\n")
    except OSError as exc:
        raise BusError(f"config key zenoh.password_file: cannot read {path!r}: "
                       f"{exc.strerror}") from None


def json_default(o: Any) -> Any:
    """JSON fallback for records (``to_dict``: ``records.Alert``, ``records.Status``), numpy
    scalars/arrays (``tolist``) and other odd types."""
    to_dict = getattr(o, "to_dict", None)
    if callable(to_dict):
        return to_dict()
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "item"):
        return o.item()
    return str(o)


def _finite(o: Any) -> Any:
    """Replace non-finite floats by None so the payload is strict JSON; a record
    (``records.Alert``, ``records.Status``: ``to_dict``) becomes its JSON object here, on the
    bus thread (the loop thread only built it)."""
    to_dict = getattr(o, "to_dict", None)
    if callable(to_dict):
        return _finite(to_dict())
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def dumps(obj: Any) -> str:
    """Strict JSON of ``obj`` (a record becomes its ``to_dict`` here, on the bus thread; a
    non-finite float becomes null). The usual payload has no NaN: it is encoded in one pass of
    the C encoder (records through :func:`json_default`); only one that has a NaN or an
    infinity is walked by :func:`_finite` first (a walk in Python, holding the GIL on the bus
    thread while the loop thread may be waiting for it: issue 13)."""
    try:
        return json.dumps(obj, default=json_default, separators=(",", ":"), allow_nan=False)
    except ValueError:              # a non-finite float somewhere: null in its place
        return json.dumps(_finite(obj), default=json_default, separators=(",", ":"),
                          allow_nan=False)


class Bus:
    """One Zenoh session in peer mode publishing one vehicle's status and alerts."""

    def __init__(self, vehicle: str, listen: Iterable[str] = ("tcp/127.0.0.1:7447",),
                 connect: Iterable[str] = (), key_prefix: str = "ftc", alert_history: int = 50,
                 security: Security | None = None,
                 on_setpoint: Callable[[bytes], None] | None = None):
        self.vehicle = vehicle
        self.on_setpoint = on_setpoint
        self.security = security
        self.listen = list(listen)
        self.connect = list(connect)
        self.base = f"{key_prefix}/{vehicle}"
        self.session: zenoh.Session | None = None
        self._alerts: collections.deque[Any] = collections.deque()     # records or dicts
        self._history: collections.deque[Any] = collections.deque(maxlen=alert_history)
        self._status: Any = None
        self._status_new = False
        self._summary: dict = {}
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = False
        self._thread: threading.Thread | None = None
        self._entities: list[Any] = []
        self._token: zenoh.LivelinessToken | None = None
        self.stats: collections.Counter[str] = collections.Counter()
        # a ftc_service.looptrace.LoopTrace (FTC_LOOP_TRACE): the publisher thread's puts in it
        self.trace: Any = None

    # ------------------------------------------------------------------ life cycle
    @property
    def is_open(self) -> bool:
        return self.session is not None

    def configure(self, zenoh_cfg) -> None:
        """Take TLS and access control from an ``config.ZenohConfig`` (before ``open``)."""
        self.security = Security.from_config(zenoh_cfg)

    def open(self) -> Bus:
        if self.security is not None:
            self.security.check(self.listen, self.connect)
        conf = zenoh_config("peer", self.listen, self.connect, self.security)
        try:
            self.session = zenoh.open(conf)
        except Exception as exc:  # zenoh.ZError: bad endpoint, port in use, ...
            what = f"--zenoh-listen {','.join(self.listen)}"
            if self.connect:
                what += f" / --zenoh-connect {','.join(self.connect)}"
            raise BusError(f"{what}: cannot open the Zenoh session: {exc}".replace("\n", " ")) \
                from None
        try:
            s = self.session
            enc = zenoh.Encoding.APPLICATION_JSON
            self._status_pub = s.declare_publisher(
                f"{self.base}/status", encoding=enc,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.DATA, reliability=zenoh.Reliability.BEST_EFFORT)
            self._alert_pub = s.declare_publisher(
                f"{self.base}/alert", encoding=enc,
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.INTERACTIVE_HIGH, reliability=zenoh.Reliability.RELIABLE)
            self._queryable = s.declare_queryable(f"{self.base}/state", self._on_query)
            self._token = s.liveliness().declare_token(f"{self.base}/alive")
            self._entities = [self._status_pub, self._alert_pub, self._queryable]
            if self.on_setpoint is not None:
                self._entities.append(s.declare_subscriber(f"{self.base}/setpoint",
                                                           self._on_setpoint_sample))
        except Exception:
            self.close()
            raise
        self._thread = threading.Thread(target=self._run, name="ftc-bus", daemon=True)
        self._thread.start()
        sec = self.security
        log.info("Zenoh session %s: peer, listening on %s%s; keys %s/{status,alert,state,alive}"
                 "%s", self.session.zid(), self.listen,
                 f", connecting to {self.connect}" if self.connect else "", self.base,
                 f"; access control {sec.acl}" if sec is not None and sec.acl != "open" else "")
        return self

    def close(self, drain_timeout_s: float = 2.0) -> None:
        """Publish the alerts still queued (bounded wait), then undeclare and close the session."""
        if self._thread is not None:
            deadline = time.monotonic() + drain_timeout_s
            while self._alerts and time.monotonic() < deadline and self._thread.is_alive():
                self._wake.set()
                time.sleep(0.005)
            self._stop = True
            self._wake.set()
            self._thread.join(timeout=drain_timeout_s)
            self._thread = None
            if self._alerts:
                log.warning("%d alerts were still queued at shutdown", len(self._alerts))
        session, self.session = self.session, None
        if session is None:
            return
        for ent in [self._token] + self._entities[::-1]:
            if ent is None:
                continue
            try:
                ent.undeclare()
            except Exception as exc:  # already gone
                log.debug("undeclare: %r", exc)
        self._token = None
        self._entities = []
        try:
            session.close()
        except Exception as exc:
            log.debug("session close: %r", exc)

    def __enter__(self) -> Bus:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ tick-side API
    def publish_alert(self, alert: Any) -> bool:
        """Queue an alert (O(1), never blocks). False only if the huge queue is full."""
        with self._lock:
            self._history.append(alert)
            if len(self._alerts) >= ALERT_QUEUE_MAX:
                self.stats["alerts_overflow"] += 1
                return False
            self._alerts.append(alert)
        self._wake.set()
        return True

    def publish_status(self, status: Any) -> None:
        """Offer the latest status; the thread publishes the newest one (older are superseded)."""
        with self._lock:
            self._status = status
            self._status_new = True
        self._wake.set()

    def set_summary(self, summary: dict) -> None:
        with self._lock:
            self._summary = dict(summary)

    # ------------------------------------------------------------------ publisher thread
    def _run(self) -> None:
        while True:
            self._wake.wait(0.2)
            self._wake.clear()
            while True:
                with self._lock:
                    alert = self._alerts[0] if self._alerts else None
                if alert is None:
                    break
                try:
                    self._alert_pub.put(dumps(alert))
                    self.stats["alerts_sent"] += 1
                except Exception as exc:
                    self.stats["alert_errors"] += 1
                    log.error("alert publish failed (will retry): %r", exc)
                    if self._stop:
                        return
                    time.sleep(0.05)
                    continue
                with self._lock:
                    self._alerts.popleft()
            with self._lock:
                status = self._status if self._status_new else None
                self._status_new = False
            if status is not None:
                t0 = time.monotonic()
                try:
                    self._status_pub.put(dumps(status))
                    self.stats["status_sent"] += 1
                except Exception as exc:
                    self.stats["status_errors"] += 1
                    log.debug("status publish failed: %r", exc)
                if self.trace is not None:
                    self.trace.event("bus_status", t0, time.monotonic())
            if self._stop:
                return

    def _on_setpoint_sample(self, sample: zenoh.Sample) -> None:
        """A put on ``<base>/setpoint`` (Zenoh's thread): its bytes to ``on_setpoint``."""
        self.stats["setpoint_samples"] += 1
        cb = self.on_setpoint
        if cb is None:
            return
        try:
            cb(sample.payload.to_bytes())
        except Exception as exc:        # never let a bad sample kill Zenoh's callback thread
            self.stats["setpoint_errors"] += 1
            log.warning("setpoint sample not handed over: %r", exc)

    def _on_query(self, query: zenoh.Query) -> None:
        with self._lock:
            reply = {"vehicle": self.vehicle, "status": self._status, "config": self._summary,
                     "alerts": list(self._history)}
        try:
            query.reply(f"{self.base}/state", dumps(reply),
                        encoding=zenoh.Encoding.APPLICATION_JSON)
            self.stats["queries"] += 1
        except Exception as exc:
            log.warning("state query reply failed: %r", exc)

    # ------------------------------------------------------------------ introspection
    @property
    def alert_history(self) -> list[dict]:
        """The last ``alert_history`` alerts as JSON objects."""
        with self._lock:
            hist = list(self._history)
        return [_finite(a) for a in hist]

    def pending_alerts(self) -> int:
        return len(self._alerts)

