"""MAVLink 2 message signing for both ends.

Signing is off by default and on when ``mavlink.signing_key_file`` names a private key file
(``config.MavlinkConfig.signing_key`` reads and checks it). With signing on:

* every packet we send is signed with our link id and a timestamp that never goes backwards
  (10 us units since 2015-01-01, at least the wall clock, +1 per packet);
* an incoming packet is accepted only with a valid signature whose timestamp is newer than the
  last one accepted from its stream ``(link_id, system, component)``; a stream we have not seen
  is accepted only if its timestamp is at most one minute behind ours (the MAVLink rule). Each
  rejection is named: ``unsigned``, ``bad_signature`` (wrong key or forged), ``replayed``
  (timestamp not newer than its stream's), ``stale_timestamp`` (new stream, too old). Only a
  HEARTBEAT may come unsigned, and only with ``mavlink.accept_unsigned_heartbeat = true``.

pymavlink 2.4.50's ``MAVLink.check_signature`` stores the packet's timestamp as its stream's
*before* it verifies the signature: one forged packet with a future timestamp and a valid
(link, system, component) makes every later legitimate packet of that stream look replayed.
:class:`SignedMAVLink` verifies first and only then moves the stream (and our) timestamp.

:class:`TimestampStore` keeps the timestamps across restarts in ``mavlink.signing_timestamp_file``
(JSON, one entry per local endpoint ``system/component/link_id``, so the simulator and the
service may share one file; updates under an ``flock`` on ``FILE.lock``, written atomically).
Stored: the streams' last accepted timestamps (a restarted endpoint refuses replays of what it
accepted before) and our own timestamp plus a reserve (:data:`RESERVE_10US`), so that after a
crash -- even SIGKILL between two saves -- our outgoing timestamps still never go backwards.
The file is written every ``save_interval_s`` while we send and at close. After a SIGKILL,
packets accepted during the last interval before the kill are not in the file (default 0.1 s).
"""
from __future__ import annotations

import fcntl
import hashlib
import hmac
import json
import logging
import os
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from config import ConfigError

from .dialect import mavlink

__all__ = ["read_signing_key", "SigningSettings", "SignedMAVLink", "TimestampStore",
           "SIGNING_REASONS", "mavlink_time_now", "MAVLINK_EPOCH_UNIX", "NEW_STREAM_WINDOW_10US",
           "RESERVE_10US"]

log = logging.getLogger("ftc_mavlink.signing")

MAVLINK_EPOCH_UNIX = 1420070400          # 2015-01-01T00:00:00Z, origin of signing timestamps
NEW_STREAM_WINDOW_10US = 6000 * 1000     # a new stream may be one minute behind us
RESERVE_10US = 300_000                   # 3 s: stored own timestamp is ahead of the one in use
SIGNING_REASONS = ("unsigned", "bad_signature", "replayed", "stale_timestamp")
_SIG = struct.Struct("<IH")


def mavlink_time_now(clock: Callable[[], float] = time.time) -> int:
    """Current signing timestamp: 10 us units since 2015-01-01 UTC."""
    return int((clock() - MAVLINK_EPOCH_UNIX) * 100_000)


def _check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"config key {key}: {msg}")


def read_signing_key(path: str, key: str = "mavlink.signing_key_file") -> bytes | None:
    """The signing secret read from the key file ``path`` (None when ``path`` is "": signing off).

    The file holds 32 bytes, raw or as 64 hex digits (surrounding whitespace ignored); it
    must be a regular file that neither group nor others may access (chmod 600). A relative
    path is taken from the working directory. ConfigError names the key otherwise.
    """
    if not path:
        return None
    k = key
    import os
    import stat as st_
    try:
        info = os.stat(path)
    except OSError as exc:
        raise ConfigError(f"config key {k}: cannot read {path!r}: "
                          f"{exc.strerror or exc}") from None
    _check(st_.S_ISREG(info.st_mode), k, f"{path!r} is not a regular file")
    mode = st_.S_IMODE(info.st_mode)
    _check(not mode & 0o077, k, f"{path!r} is accessible by group/others (mode "
           f"{mode:04o}); a signing key must be private: chmod 600 {path}")
    try:
        with open(path, "rb") as fh:
            data = fh.read(200)
    except OSError as exc:
        raise ConfigError(f"config key {k}: cannot read {path!r}: "
                          f"{exc.strerror or exc}") from None
    if len(data) == 32:
        secret = data
    else:
        txt = data.strip()
        try:
            secret = bytes.fromhex(txt.decode("ascii")) if len(txt) == 64 else b""
        except (UnicodeDecodeError, ValueError):
            secret = b""
        _check(len(secret) == 32, k, f"{path!r} must hold a 32-byte secret: 64 hex "
               f"digits or 32 raw bytes (got {len(data)} bytes)")
    _check(any(secret), k, f"{path!r}: an all-zero key is not a secret")
    return secret


@dataclass(frozen=True)
class SigningSettings:
    """What an endpoint needs to sign and verify (built from ``[mavlink]`` by
    :meth:`from_config`)."""
    secret: bytes
    link_id: int = 0
    accept_unsigned_heartbeat: bool = False
    timestamp_file: str = ""
    save_interval_s: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.secret, (bytes, bytearray)) or len(self.secret) != 32:
            raise ValueError("signing secret must be 32 bytes")
        if not 0 <= self.link_id <= 255:
            raise ValueError("signing link id must be in 0..255")

    def __repr__(self) -> str:   # never print the secret
        return (f"SigningSettings(key_id={self.key_id}, link_id={self.link_id}, "
                f"accept_unsigned_heartbeat={self.accept_unsigned_heartbeat}, "
                f"timestamp_file={self.timestamp_file!r})")

    @property
    def key_id(self) -> str:
        """A short fingerprint of the secret (to tell keys apart in logs and files)."""
        return hashlib.sha256(b"ftc-mavlink key id" + bytes(self.secret)).hexdigest()[:12]

    @classmethod
    def from_config(cls, mc, key: str = "mavlink") -> SigningSettings | None:
        """Settings from an ``config.MavlinkConfig``; None when signing is off.
        Raises ``config.ConfigError`` naming the key on a bad key file."""
        secret = read_signing_key(mc.signing_key_file, f"{key}.signing_key_file")
        if secret is None:
            return None
        return cls(secret=secret, link_id=mc.signing_link_id,
                   accept_unsigned_heartbeat=mc.accept_unsigned_heartbeat,
                   timestamp_file=mc.signing_timestamp_file)


class SignedMAVLink(mavlink.MAVLink):
    """pymavlink's ``MAVLink`` (robust parsing on) with signing done right.

    ``sig_fail`` holds why the last decoded frame failed its signature check (one of
    :data:`SIGNING_REASONS`) or None; a failed frame comes out of the parser as BAD_DATA whose
    reason is ``"signature <why>"``. Without settings it neither signs nor checks.
    """

    def __init__(self, srcSystem: int, srcComponent: int,
                 settings: SigningSettings | None = None) -> None:
        super().__init__(None, srcSystem=srcSystem, srcComponent=srcComponent)
        self.robust_parsing = True
        self.sig_fail: str | None = None
        self.accept_unsigned_heartbeat = False
        if settings is not None:
            s = self.signing
            s.secret_key = bytes(settings.secret)
            s.link_id = settings.link_id
            s.sign_outgoing = True
            s.timestamp = mavlink_time_now()
            s.allow_unsigned_callback = SignedMAVLink._allow_unsigned
            self.accept_unsigned_heartbeat = settings.accept_unsigned_heartbeat

    @staticmethod
    def _allow_unsigned(mav: SignedMAVLink, msg_id: int) -> bool:
        # pymavlink asks this both for unsigned frames and for signed frames that failed
        if mav.sig_fail is not None:
            return False                    # signed but bad: never let it through
        if mav.accept_unsigned_heartbeat and msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return True
        mav.sig_fail = "unsigned"
        return False

    def decode(self, msgbuf: bytearray):
        self.sig_fail = None
        try:
            return super().decode(msgbuf)
        except mavlink.MAVError:
            if self.sig_fail is not None:
                raise mavlink.MAVError(f"signature {self.sig_fail}") from None
            raise

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """Verify the signature first; only a genuine packet may move the timestamps."""
        s = self.signing
        key = s.secret_key
        if key is None or len(msgbuf) < 13:
            self.sig_fail = "bad_signature"
            return False
        digest = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            self.sig_fail = "bad_signature"
            return False
        tlow, thigh = _SIG.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = s.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                self.sig_fail = "replayed"
                return False
        elif timestamp + NEW_STREAM_WINDOW_10US < s.timestamp:
            self.sig_fail = "stale_timestamp"
            return False
        s.stream_timestamps[stream] = timestamp
        if timestamp > s.timestamp:
            s.timestamp = timestamp
        return True


class TimestampStore:
    """Signing timestamps of one local endpoint in a JSON file shared by several endpoints.

    ``identity`` = ``"system/component/link_id"`` of the local endpoint; ``key_id`` the key's
    fingerprint (an entry written under another key is ignored: its streams are another key's).
    :meth:`load` raises ``config.ConfigError`` naming ``config_key`` if the file exists but
    cannot be read or parsed (starting afresh would reopen every replay); :meth:`save` writes
    now and raises OSError; :meth:`submit` hands a snapshot to a writer thread (the event loop
    never waits on the disk). Writes never go back: each merges the last one written (own
    timestamp and every stream's: the maximum), whatever order they come in.
    """

    FORMAT = "ftc-mavlink-signing-timestamps/1"

    def __init__(self, path: str, identity: str, key_id: str,
                 config_key: str = "mavlink.signing_timestamp_file") -> None:
        self.path = str(path)
        self.identity = identity
        self.key_id = key_id
        self.config_key = config_key
        self.saves = 0
        self.errors = 0
        self.last_error: OSError | None = None
        self.durable_own = 0                    # own timestamp in the file (as last written)
        self._written: dict = {}                # streams as last written
        self._write_lock = threading.Lock()
        self._cv = threading.Condition()
        self._pending: tuple[int, dict] | None = None
        self._busy = False
        self._stop = False
        self._thread: threading.Thread | None = None

    def _error(self, msg: str):
        return ConfigError(f"config key {self.config_key}: {self.path!r}: {msg}")

    def _lock(self):
        fd = os.open(self.path + ".lock", os.O_RDWR | os.O_CREAT, 0o600)
        fcntl.flock(fd, fcntl.LOCK_EX)
        return fd

    def _read_all(self) -> dict:
        try:
            with open(self.path, "rb") as fh:
                raw = fh.read()
        except FileNotFoundError:
            return {"format": self.FORMAT, "endpoints": {}}
        data = json.loads(raw.decode("utf-8"))
        if not isinstance(data, dict) or data.get("format") != self.FORMAT \
                or not isinstance(data.get("endpoints"), dict):
            raise ValueError(f"not a {self.FORMAT} file")
        return data

    def load(self) -> tuple[int, dict[tuple[int, int, int], int]]:
        """(own timestamp, {stream: last accepted timestamp}); (0, {}) when nothing is stored."""
        try:
            fd = self._lock()
        except OSError as exc:
            raise self._error(f"cannot lock: {exc.strerror or exc}") from None
        try:
            data = self._read_all()
        except OSError as exc:
            raise self._error(f"cannot read: {exc.strerror or exc}") from None
        except (ValueError, UnicodeDecodeError) as exc:
            raise self._error(f"corrupt signing timestamp file ({exc}); remove it only if no "
                              f"old packet can be replayed") from None
        finally:
            os.close(fd)
        entry = data["endpoints"].get(self.identity)
        if not isinstance(entry, dict) or entry.get("key_id") != self.key_id:
            return 0, {}
        try:
            own = int(entry.get("timestamp", 0))
            streams = {}
            for k, v in dict(entry.get("streams", {})).items():
                link, sysid, comp = (int(x) for x in str(k).split("/"))
                streams[(link, sysid, comp)] = int(v)
        except (TypeError, ValueError) as exc:
            raise self._error(f"corrupt entry {self.identity!r} ({exc})") from None
        return own, streams

    def save(self, own: int, streams: dict, clean: bool = False) -> None:
        """Write now (merged with what was written before); OSError on failure."""
        with self._write_lock:
            own = max(int(own), self.durable_own)
            merged = dict(self._written)
            for k, t in streams.items():
                if t > merged.get(k, -1):
                    merged[k] = int(t)
            self._write(own, merged, clean)
            self.durable_own = own
            self._written = merged
            self.saves += 1

    # ---------------------------------------------------------------- writer thread
    def submit(self, own: int, streams: dict) -> None:
        """Save this snapshot soon, from the writer thread (the latest snapshot wins)."""
        with self._cv:
            self._pending = (own, streams)
            if self._thread is None:
                self._thread = threading.Thread(target=self._worker, daemon=True,
                                                name="ftc-mavlink-timestamps")
                self._thread.start()
            self._cv.notify()

    def _worker(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._stop:
                    self._cv.wait()
                if self._pending is None:
                    return
                job, self._pending = self._pending, None
                self._busy = True
            try:
                self.save(*job)
            except OSError as exc:
                self.errors += 1
                self.last_error = exc
                if self.errors in (1, 10, 100, 1000):
                    log.warning("cannot save signing timestamps to %s: %s (%d failures)",
                                self.path, exc, self.errors)
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every submitted snapshot is written (or failed); False on timeout."""
        end = time.monotonic() + timeout
        with self._cv:
            while self._pending is not None or self._busy:
                left = end - time.monotonic()
                if left <= 0 or self._thread is None:
                    return False
                self._cv.wait(left)
        return True

    def stop(self) -> None:
        """Finish pending writes and end the writer thread."""
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(5.0)

    def _write(self, own: int, streams: dict, clean: bool) -> None:
        fd = self._lock()
        try:
            try:
                data = self._read_all()
            except (ValueError, UnicodeDecodeError, OSError) as exc:
                log.warning("signing timestamp file %s unreadable (%s): rewriting it with this "
                            "endpoint's entry only", self.path, exc)
                data = {"format": self.FORMAT, "endpoints": {}}
            data["endpoints"][self.identity] = {
                "key_id": self.key_id,
                "timestamp": int(own),
                "streams": {f"{a}/{b}/{c}": int(t) for (a, b, c), t in streams.items()},
                "updated_unix": round(time.time(), 3),
                "clean": bool(clean),
            }
            tmp = f"{self.path}.{os.getpid()}.tmp"
            try:
                wfd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
                try:
                    os.write(wfd, json.dumps(data, indent=1, sort_keys=True).encode())
                    if clean:
                        os.fsync(wfd)
                finally:
                    os.close(wfd)
                os.replace(tmp, self.path)
            except OSError:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
                raise
        finally:
            os.close(fd)
