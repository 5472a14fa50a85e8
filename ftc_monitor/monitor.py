"""``ftc-monitor``: a ground-station view of one or all FTC services over Zenoh.

    ftc-monitor [--zenoh-connect EP ...] [--vehicle ID|all] [--json] [--duration S]

Connects in client mode (default ``tcp/127.0.0.1:7447``, the service's default listener; it waits
for the service if it is not up yet; ``tls/HOST:PORT`` endpoints are verified with the config's
``zenoh.tls_root_ca``), subscribes to ``<p>/<id>/status`` and ``<p>/<id>/alert``
and to the ``<p>/<id>/alive`` liveliness tokens. The human view keeps one live status line per
vehicle (mode, controller, fault, loop rate) and prints every alert on its own line; ``--json``
prints one JSON object per line instead: every alert and status payload as received, plus
``{"event": "service_alive"|"service_lost", "vehicle": ID}`` when a token appears or goes.
"""
from __future__ import annotations

import argparse
import json
import queue
import signal
import sys
import time

import config
from config.arguments import positive_seconds
from ftc_service.cli import OneLineParser, check_vehicle

__all__ = ["main", "format_status", "format_alert"]

PROG = "ftc-monitor"
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def _endpoint(txt: str) -> str:
    from ftc_service.bus import check_endpoint
    try:
        return check_endpoint(txt)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _vehicle(txt: str) -> str:
    return txt if txt == "all" else check_vehicle(txt)


def build_parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Watch FTC services: live status line and alerts.")
    p.add_argument("--config", metavar="FILE", help="TOML laid over the packaged defaults "
                   "(zenoh.key_prefix)")
    p.add_argument("--zenoh-connect", metavar="ENDPOINT", type=_endpoint, action="append",
                   help=f"Zenoh endpoint of a service or router (default {DEFAULT_CONNECT}); "
                        "repeatable")
    p.add_argument("--vehicle", metavar="ID", type=_vehicle, default="all",
                   help="vehicle id to watch, or 'all' (default)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--alerts-only", action="store_true",
                   help="do not show status (with --json: print alerts and service events only)")
    p.add_argument("--duration", metavar="S", type=positive_seconds,
                   help="exit after S seconds (wall clock)")
    return p


def format_status(st: dict) -> str:
    f = st.get("fault") or None
    if f:
        fault = f"{f.get('actuator') or '?'}/{f.get('kind') or '?'}"
        if not f.get("active", True):
            fault += "(cleared)"
    else:
        fault = "none"
    lp = st.get("loop") or {}
    rate = lp.get("rate_hz")
    p99 = lp.get("tick_us_p99")
    cmd = st.get("commands") or {}
    return (f"{st.get('vehicle')} t={st.get('t', 0):8.2f}s mode={st.get('mode'):<9} "
            f"ctrl={st.get('controller') or '-':<14} fault={fault:<18} "
            f"loop={rate if rate is not None else '-'}Hz p99={p99 if p99 is not None else '-'}us "
            f"missed={lp.get('missed', '-')} "
            f"cmd=[{cmd.get('aileron', 0):+.3f},{cmd.get('rudder', 0):+.3f}]rad"
            + _format_setpoint(st))


def _format_setpoint(st: dict) -> str:
    """`` sp=heading 30.0deg err=+0.21deg`` when the status carries a setpoint, else ''."""
    sp = st.get("setpoint")
    if not isinstance(sp, dict):
        return ""
    key = next((k for k in ("heading_deg", "roll_deg") if k in sp), None)
    if key is None:
        return ""
    err = st.get("tracking_error_deg")
    err_s = f"{err:+.2f}deg" if isinstance(err, (int, float)) else "-"
    return f" sp={key[:-4]} {sp[key]:.1f}deg err={err_s}"


def format_alert(a: dict) -> str:
    ev = a.get("event")
    head = f"[{a.get('vehicle')} t={a.get('t', 0):.3f}s #{a.get('seq')}] {str(ev).upper()}"
    if ev in ("fault_detected", "fault_cleared", "fault_unrecoverable"):
        return (f"{head} actuator={a.get('actuator')} kind={a.get('kind')} "
                f"channels={a.get('channels')}"
                + (f" reason={a['reason']}" if a.get("reason") else ""))
    if ev == "controller_switched":
        return f"{head} {a.get('from')} -> {a.get('to')}"
    extra = {k: v for k, v in a.items() if k not in ("event", "vehicle", "t", "seq")}
    return f"{head} {json.dumps(extra) if extra else ''}".rstrip()


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config.load(args.config)
    except config.ConfigError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    import zenoh

    from ftc_service.bus import BusError, Security, zenoh_config
    connect = args.zenoh_connect or [DEFAULT_CONNECT]
    # a ground station verifies a tls/ service with zenoh.tls_root_ca (unset: the public web
    # roots); access control is the service's business, not ours; with a service that
    # authenticates we log in as zenoh.user (password in zenoh.password_file)
    sec = Security(tls_root_ca=cfg.zenoh.tls_root_ca, key_prefix=cfg.zenoh.key_prefix,
                   user=cfg.zenoh.user, password_file=cfg.zenoh.password_file)
    try:
        sec.check()
    except BusError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    prefix = cfg.zenoh.key_prefix
    vid = "*" if args.vehicle == "all" else args.vehicle
    deadline = time.monotonic() + args.duration if args.duration else None
    signal.signal(signal.SIGTERM, _sigterm)
    out = sys.stdout
    tty = out.isatty() and not args.json
    events: queue.SimpleQueue = queue.SimpleQueue()

    def emit_line(text: str) -> None:
        if tty:
            out.write("\r\x1b[K")
        out.write(text + "\n")
        out.flush()

    def left() -> float | None:
        return None if deadline is None else deadline - time.monotonic()

    session = None
    subs = []
    try:
        waited = False
        while session is None:
            try:
                session = zenoh.open(zenoh_config("client", connect=connect, security=sec))
            except zenoh.ZError:
                if not waited:
                    msg = f"waiting for a Zenoh peer at {', '.join(connect)} .."
                    if args.json:
                        print(msg, file=sys.stderr)
                    else:
                        emit_line(msg)
                    waited = True
                if (rem := left()) is not None and rem <= 0:
                    return 0
                time.sleep(0.2)
        if not args.json:
            emit_line(f"connected to {', '.join(connect)}; watching {prefix}/{vid}")

        def on_sample(kind):
            def cb(s):
                try:
                    events.put((kind, json.loads(s.payload.to_string())))
                except (ValueError, UnicodeDecodeError):
                    events.put(("bad", str(s.key_expr)))
            return cb

        def on_alive(s):
            parts = str(s.key_expr).split("/")
            veh = parts[-2] if len(parts) >= 2 else str(s.key_expr)
            events.put(("alive" if s.kind == zenoh.SampleKind.PUT else "lost", veh))

        subs.append(session.declare_subscriber(f"{prefix}/{vid}/alert", on_sample("alert")))
        if not args.alerts_only:
            subs.append(session.declare_subscriber(f"{prefix}/{vid}/status", on_sample("status")))
        subs.append(session.liveliness().declare_subscriber(f"{prefix}/{vid}/alive", on_alive,
                                                            history=True))
        last_line: dict[str, str] = {}
        last_print = 0.0
        while True:
            rem = left()
            if rem is not None and rem <= 0:
                break
            try:
                kind, obj = events.get(timeout=0.2 if rem is None else max(0.0, min(0.2, rem)))
            except queue.Empty:
                continue
            if kind == "bad":
                print(f"{PROG}: ignored a non-JSON sample on {obj}", file=sys.stderr)
                continue
            if kind in ("alive", "lost"):
                if args.json:
                    emit_line(json.dumps({"event": "service_" + kind, "vehicle": obj}))
                else:
                    emit_line(f"[{obj}] service {'up' if kind == 'alive' else 'LOST'}")
                continue
            if args.json:
                emit_line(json.dumps(obj))
                continue
            if kind == "alert":
                emit_line(format_alert(obj))
                if obj.get("vehicle") in last_line and tty:
                    out.write(last_line[obj["vehicle"]])
                    out.flush()
                continue
            line = format_status(obj)
            last_line[str(obj.get("vehicle"))] = line
            if tty:
                out.write("\r\x1b[K" + line)
                out.flush()
            elif time.monotonic() - last_print >= 1.0:
                emit_line(line)
                last_print = time.monotonic()
    except KeyboardInterrupt:
        pass
    except BrokenPipeError:
        return 0
    finally:
        for s in subs:
            try:
                s.undeclare()
            except Exception:
                pass
        if session is not None:
            session.close()
        if tty:
            out.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
