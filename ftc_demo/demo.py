"""The main job in one command: ``python -m ftc_demo.demo`` (``./run-demo``).

Starts the simulator in real time with an aileron fault a few seconds in, the FTC service and a
ground-station monitor (all on free loopback ports, so it does not collide with anything already
running), shows the detection and the controller switch as they happen, ends by itself, prints a
summary (detection delay, isolation, controller, ISE of phi after the fault, loop figures) and
writes into the output directory:

- ``report.png``   roll angle, surface commands and deflections, residuals, active controller;
  with ``--setpoint``, the heading (or roll) against its setpoint and the tracking error
- ``demo.tlog``    every MAVLink packet in and out of the simulator (pymavlink tlog)
- ``truth.csv``    the simulator's ground truth
- ``summary.json`` the summary; ``status.jsonl`` / ``alerts.jsonl`` what the monitor received
- ``sim.log``, ``service.log``, ``monitor.log`` the processes' logs

``--setpoint KEY=VALUE@T`` (repeatable; ``heading_deg=30@8``, ``roll_deg=20@8``, ``clear@12``)
puts ``{"heading_deg": 30}`` (etc.) on ``ftc/<id>/setpoint`` over Zenoh once the vehicle time in
the status reaches T s (INTERFACES.md "Setpoints").
"""
from __future__ import annotations

import csv
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from config.arguments import positive_seconds
from ftc_monitor.monitor import format_alert, format_status
from ftc_service.cli import OneLineParser

PROG = "ftc-demo"


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def build_parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Run simulator + FTC service + monitor with an "
                      "actuator (or sensor) fault; print a summary, write a PNG report and the "
                      "tlog.")
    p.add_argument("--out", metavar="DIR", default="out/demo", help="output directory "
                   "(default out/demo)")
    p.add_argument("--config", metavar="FILE", help="TOML laid over the packaged defaults "
                   "(passed to all three processes)")
    p.add_argument("--duration", metavar="S", type=positive_seconds, default=15.0,
                   help="simulated (= wall, real time) seconds (default 15)")
    p.add_argument("--fault", metavar="SPEC", default="aileron:abrupt@5.0:magnitude=0.3",
                   help="fault in the ftc-sim grammar (default aileron:abrupt@5.0:magnitude=0.3)")
    p.add_argument("--seed", type=int, default=1, help="simulator seed (default 1)")
    p.add_argument("--lockstep", action="store_true",
                   help="lockstep instead of real time (faster than real time)")
    p.add_argument("--setpoint", metavar="KEY=VALUE@T", action="append", default=[],
                   type=setpoint_spec, help="put a setpoint on ftc/<id>/setpoint at vehicle "
                   "time T s: heading_deg=30@8, roll_deg=20@8 or clear@12 (repeatable)")
    return p


def setpoint_spec(text: str) -> tuple[float, dict]:
    """``KEY=VALUE@T`` -> (T s, the JSON object put). ValueError on anything else."""
    body, at, t = text.partition("@")
    try:
        when = float(t)
    except ValueError:
        when = math.nan
    if not at or not math.isfinite(when) or when < 0:
        raise ValueError(f"expected KEY=VALUE@T with T >= 0 s, got {text!r}")
    if body == "clear":
        return when, {"clear": True}
    key, eq, value = body.partition("=")
    if key not in ("heading_deg", "roll_deg") or not eq:
        raise ValueError(f"expected heading_deg=X@T, roll_deg=X@T or clear@T, got {text!r}")
    return when, {key: float(value)}


SERVICE_STARTUP_S = 180.0    # bound on the service coming up (s)


class _Child:
    def __init__(self, name: str, args: list[str], out: Path, stdout_pipe: bool = False):
        self.name = name
        self.log_path = out / f"{name}.log"
        self._fh = open(self.log_path, "wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.p = subprocess.Popen(args, stdout=subprocess.PIPE if stdout_pipe else self._fh,
                                  stderr=self._fh, env=env, start_new_session=True)

    def stop(self, timeout: float = 5.0) -> None:
        try:
            if self.p.poll() is None:
                self.p.terminate()
                try:
                    self.p.wait(timeout)
                except subprocess.TimeoutExpired:
                    self.p.kill()
                    self.p.wait(timeout)
        finally:
            self._fh.close()


def _read_truth(path: Path) -> dict[str, list[float]]:
    cols: dict[str, list[float]] = {}
    with open(path) as fh:
        for row in csv.DictReader(fh):
            for k, v in row.items():
                try:
                    cols.setdefault(k, []).append(float(v) if v not in ("", None) else math.nan)
                except ValueError:
                    cols.setdefault(k, []).append(math.nan)
    return cols


def _ise(t: list[float], x: list[float], t0: float, t1: float | None = None) -> float:
    tot = 0.0
    for i in range(len(t) - 1):
        if t[i] >= t0 and (t1 is None or t[i] < t1):
            tot += x[i] ** 2 * (t[i + 1] - t[i])
    return tot


def _plot(out: Path, truth: dict, statuses: list[dict], alerts: list[dict], onset: float,
          models: list[str], title: str, t_end: float,
          setpoints: list[tuple[float, dict]] | None = None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    t = np.asarray(truth.get("t", []))
    rows = 5 if setpoints else 4
    fig, ax = plt.subplots(rows, 1, figsize=(11, 11 + 2.5 * (rows - 4)), sharex=True)
    ax[0].plot(t, np.degrees(truth.get("phi", [])), label="φ (truth)")
    ax[0].set_ylabel("roll φ (deg)")
    ax[1].plot(t, truth.get("cmd_aileron", []), label="aileron command")
    ax[1].plot(t, truth.get("delta_aileron", []), "--", label="aileron deflection")
    ax[1].plot(t, truth.get("cmd_rudder", []), label="rudder command")
    ax[1].plot(t, truth.get("delta_rudder", []), "--", label="rudder deflection")
    ax[1].set_ylabel("surface (rad)")
    if statuses:
        ts = np.array([s["t"] for s in statuses])
        res = [s.get("residual") or [] for s in statuses]
        p = max((len(r) for r in res), default=0)
        for j in range(p):
            ax[2].plot(ts, [r[j] if len(r) > j else np.nan for r in res], label=f"r{j}")
        names = list(models) or sorted({s.get("controller") or "?" for s in statuses})
        idx = [names.index(s["controller"]) if s.get("controller") in names else np.nan
               for s in statuses]
        ax[3].step(ts, idx, where="post")
        ax[3].set_yticks(range(len(names)))
        ax[3].set_yticklabels(names)
    ax[2].set_ylabel("residual (status, 10 Hz)")
    ax[3].set_ylabel("active controller")
    ax[3].set_xlabel("vehicle time (s)")
    for a in ax:
        a.axvline(onset, color="k", ls=":", lw=1)
        for al in alerts:
            if al["event"] == "fault_detected":
                a.axvline(al["t"], color="r", ls="--", lw=1)
            elif al["event"] == "controller_switched":
                a.axvline(al["t"], color="g", ls="--", lw=0.8)
        a.grid(alpha=0.3)
    from matplotlib.lines import Line2D
    ax[0].legend(handles=[Line2D([], [], color="C0", label="φ (truth)"),
                          Line2D([], [], color="k", ls=":", label="fault onset"),
                          Line2D([], [], color="r", ls="--", label="fault_detected"),
                          Line2D([], [], color="g", ls="--", label="controller_switched")],
                 loc="upper right", fontsize=8)
    if setpoints:
        _plot_tracking(ax[4], t, truth, statuses, setpoints, t_end)
        ax[3].set_xlabel("")
    ax[-1].set_xlim(0, t_end)
    ax[1].legend(loc="upper right", fontsize=8)
    if ax[2].lines:
        ax[2].legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path = out / "report.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_tracking(ax, t, truth: dict, statuses: list[dict],
                   setpoints: list[tuple[float, dict]], t_end: float) -> None:
    """The tracked angle (truth) against its setpoint (as put), and the service's tracking
    error (status ``tracking_error_deg``)."""
    import numpy as np
    key = "roll_deg" if any("roll_deg" in o for _, o in setpoints) else "heading_deg"
    state = "phi" if key == "roll_deg" else "psi"
    ax.plot(t, np.degrees(truth.get(state, [])), label=f"{'φ' if state == 'phi' else 'ψ'} "
            "(truth)")
    tt, vv, cur = [0.0], [0.0], 0.0               # no setpoint: regulated to 0
    for when, obj in sorted(setpoints, key=lambda x: x[0]):
        cur = float(obj.get(key, 0.0)) if key in obj or "clear" in obj else cur
        tt.append(when)
        vv.append(cur)
    tt.append(t_end)
    vv.append(cur)
    ax.step(tt, vv, where="post", color="k", ls="--", label="setpoint (put)")
    if statuses:
        ts = [s["t"] for s in statuses]
        te = [s.get("tracking_error_deg") for s in statuses]
        ax.plot(ts, [np.nan if e is None else e for e in te], color="C3",
                label="tracking error (status)")
    ax.set_ylabel(f"{key.split('_')[0]} (deg)")
    ax.set_xlabel("vehicle time (s)")
    ax.legend(loc="upper right", fontsize=8)


def _setpoint_sender(zep: str, key: str, setpoints: list[tuple[float, dict]],
                     statuses: list[dict], stop: threading.Event, sent: list[dict],
                     zc=None) -> None:
    """Put each setpoint on ``key`` once the latest status's vehicle time reaches its T
    (logged in as ``[zenoh] user`` when the configuration ``zc`` names one)."""
    import zenoh

    from ftc_service.bus import Security, zenoh_config
    sec = None if zc is None else Security(tls_root_ca=zc.tls_root_ca, user=zc.user,
                                           password_file=zc.password_file)
    pending = sorted(setpoints, key=lambda x: x[0])
    with zenoh.open(zenoh_config("client", connect=[zep], security=sec)) as s:
        while pending and not stop.wait(0.02):
            now = statuses[-1]["t"] if statuses else -1.0
            while pending and now >= pending[0][0]:
                when, obj = pending.pop(0)
                s.put(key, json.dumps(obj))
                sent.append({"t_due": when, "t_sent": now, "setpoint": obj})
                print(f">> setpoint {json.dumps(obj)} put on {key} at t = {now:.2f} s",
                      flush=True)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import config
    try:
        cfg = config.load(args.config)
        spec = config.parse_fault_spec(args.fault)
    except (config.ConfigError, ValueError) as exc:
        print(f"{PROG}: error: {'--fault ' if 'fault spec' in str(exc) else ''}{exc}",
              file=sys.stderr)
        return 2
    if spec.onset_s >= args.duration:
        print(f"{PROG}: error: --fault onset {spec.onset_s:g} s is not before --duration "
              f"{args.duration:g} s", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    udp = _free_port(socket.SOCK_DGRAM)
    zep = f"tcp/127.0.0.1:{_free_port(socket.SOCK_STREAM)}"
    vehicle = f"uav{cfg.mavlink.system_id}"
    conf = ["--config", args.config] if args.config else []
    lock = ["--lockstep"] if args.lockstep else []
    D = args.duration
    tlog, truth_csv = out / "demo.tlog", out / "truth.csv"
    for f in (tlog, truth_csv):
        f.unlink(missing_ok=True)
    print(f"== aerosonde-ftc demo: {'lockstep' if args.lockstep else 'real time'}, {D:g} s, "
          f"fault {args.fault}; output in {out}/")

    children: list[_Child] = []
    statuses: list[dict] = []
    alerts: list[dict] = []
    alive = threading.Event()
    lost = threading.Event()
    sp_stop = threading.Event()
    sp_sent: list[dict] = []
    last_line = [0.0]

    def reader(pipe):
        for raw in pipe:
            try:
                obj = json.loads(raw)
            except ValueError:
                continue
            ev = obj.get("event")
            if ev == "service_alive":
                alive.set()
                print(f"   monitor: service {obj.get('vehicle')} is up")
            elif ev == "service_lost":
                lost.set()
                print(f"   monitor: service {obj.get('vehicle')} has gone")
            elif ev:
                alerts.append(obj)
                print(f">> {format_alert(obj)}", flush=True)
            else:
                statuses.append(obj)
                now = time.monotonic()
                if now - last_line[0] >= 1.0:
                    last_line[0] = now
                    print(f"   {format_status(obj)}", flush=True)

    t_start = time.monotonic()
    try:
        svc = _Child("service", [sys.executable, "-m", "ftc_service", *conf, "--mavlink",
                                 f"udpin:127.0.0.1:{udp}", "--zenoh-listen", zep,
                                 "--duration", f"{D:g}", *lock], out)
        children.append(svc)
        mon = _Child("monitor", [sys.executable, "-m", "ftc_monitor.monitor", *conf,
                                 "--zenoh-connect", zep, "--vehicle", vehicle, "--json",
                                 "--duration", f"{D + 120:g}"], out, stdout_pipe=True)
        children.append(mon)
        th = threading.Thread(target=reader, args=(mon.p.stdout,), daemon=True)
        th.start()
        # up = its liveliness token seen; bounded generously (a cold numba cache compiles the
        # core's kernel first: ~1 min of CPU), and over at once if the service exited
        up_by = time.monotonic() + SERVICE_STARTUP_S
        while not alive.wait(0.2):
            if svc.p.poll() is not None or time.monotonic() > up_by:
                why = (f"exited with {svc.p.returncode}" if svc.p.poll() is not None
                       else f"not up within {SERVICE_STARTUP_S:g} s")
                print(f"{PROG}: error: the service did not come up ({why}; see "
                      f"{svc.log_path})", file=sys.stderr)
                return 1
        time.sleep(0.3)                      # let the subscriptions settle before flying
        if args.setpoint:
            sp_th = threading.Thread(target=_setpoint_sender, args=(
                zep, f"{cfg.zenoh.key_prefix}/{vehicle}/setpoint", args.setpoint, statuses,
                sp_stop, sp_sent, cfg.zenoh), daemon=True)
            sp_th.start()
        sim = _Child("sim", [sys.executable, "-m", "sim_bridge", *conf, "--mavlink",
                             f"udpout:127.0.0.1:{udp}", "--duration", f"{D + 1:g}",
                             "--seed", str(args.seed), "--fault", args.fault,
                             "--tlog", str(tlog), "--truth", str(truth_csv), *lock], out)
        children.append(sim)
        deadline = time.monotonic() + (D * 3 + 60)
        while svc.p.poll() is None and time.monotonic() < deadline:
            if sim.p.poll() is not None and not args.lockstep:
                break
            time.sleep(0.1)
        sp_stop.set()
        try:
            svc.p.wait(10)
        except subprocess.TimeoutExpired:
            print("   service did not end by itself: stopping it")
        svc.stop()
        sim.stop()          # it runs 1 s longer than the service: stop it once the service ends
        lost.wait(5)
        mon.stop()
        th.join(2)
    finally:
        for c in reversed(children):
            try:
                c.stop()
            except Exception:
                pass
    wall = time.monotonic() - t_start

    # ------------------------------------------------------------------ summary
    onset = spec.onset_s
    det = [a for a in alerts if a["event"] == "fault_detected"]
    sw = [a for a in alerts if a["event"] == "controller_switched"]
    early = [a for a in alerts if a["t"] < onset and a["event"] not in ("link_lost",
                                                                         "link_restored")]
    last = statuses[-1] if statuses else {}
    fault = last.get("fault") or (det[0] if det else None)
    truth = _read_truth(truth_csv) if truth_csv.exists() else {}
    tt, phi = truth.get("t", []), truth.get("phi", [])
    ise_after = _ise(tt, phi, onset, D) if tt else math.nan
    ise_before = _ise(tt, phi, 0.0, onset) if tt else math.nan
    models = list(cfg.mmst.models)
    summary = {
        "fault": args.fault,
        "onset_s": onset,
        "detected": bool(det),
        "detection_t_s": det[0]["t"] if det else None,
        "detection_delay_s": round(det[0]["t"] - onset, 6) if det else None,
        "isolated_actuator": (fault or {}).get("actuator"),
        "isolated_sensor": (fault or {}).get("sensor"),
        "kind_at_declaration": det[0]["kind"] if det else None,
        "kind_latest": (fault or {}).get("kind"),
        "expected": ({"sensor": spec.sensor, "kind": spec.kind} if spec.is_sensor
                     else {"actuator": spec.actuator, "kind": spec.kind}),
        "switches": [{"t": a["t"], "from": a["from"], "to": a["to"]} for a in sw],
        "controller_final": last.get("controller"),
        "alerts_before_onset": len(early),
        "alerts": [a["event"] for a in alerts],
        "ise_phi_after_fault_rad2s": ise_after,
        "ise_phi_before_fault_rad2s": ise_before,
        "max_abs_phi_after_fault_rad": max((abs(p) for t_, p in zip(tt, phi, strict=True)
                                            if onset <= t_ <= D), default=None),
        "loop": last.get("loop"),
        "setpoints_sent": sp_sent,
        "setpoint_final": last.get("setpoint"),
        "tracking_error_deg_final": last.get("tracking_error_deg"),
        "setpoints_refused": [a for a in alerts if a["event"] == "setpoint_refused"],
        "wall_s": round(wall, 2),
        "files": {"report": str(out / "report.png"), "tlog": str(tlog), "truth": str(truth_csv)},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    with open(out / "alerts.jsonl", "w") as fh:
        fh.writelines(json.dumps(a) + "\n" for a in alerts)
    with open(out / "status.jsonl", "w") as fh:
        fh.writelines(json.dumps(s) + "\n" for s in statuses)
    if truth:
        title = (f"aerosonde-ftc demo: {args.fault}; detected "
                 + (f"t={det[0]['t']:.3f} s ({1e3 * (det[0]['t'] - onset):.0f} ms)" if det
                    else "never"))
        put = [(x["t_sent"], x["setpoint"]) for x in sp_sent]      # when they really went
        _plot(out, truth, statuses, alerts, onset, models, title, D, put or args.setpoint)

    lp = last.get("loop") or {}
    print("\n== summary")
    print(f"   fault injected     {args.fault} (onset {onset:g} s)")
    if det:
        print(f"   detection          t = {det[0]['t']:.3f} s, delay "
              f"{1e3 * (det[0]['t'] - onset):.1f} ms")
    else:
        print("   detection          NONE")
    print(f"   isolation          actuator {summary['isolated_actuator']}"
          + (f", sensor {summary['isolated_sensor']}" if spec.is_sensor else "") + ", kind "
          f"{summary['kind_latest']} (at declaration: {summary['kind_at_declaration']})")
    chain = " -> ".join(["nominal"] + [s["to"] for s in summary["switches"]])
    print(f"   controller         {chain} (final {summary['controller_final']})")
    mx = summary["max_abs_phi_after_fault_rad"]
    print(f"   ISE of phi         after the fault ({onset:g}-{D:g} s) {ise_after:.3e} rad^2 s; "
          f"before it (0-{onset:g} s) {ise_before:.3e} rad^2 s; max |phi| after "
          f"{'-' if mx is None else f'{mx:.4f} rad'}")
    print(f"   alerts             {len(alerts)} ({', '.join(summary['alerts']) or 'none'}); "
          f"{len(early)} before onset")
    print(f"   loop               p99 tick {lp.get('tick_us_p99')} us, missed {lp.get('missed')}"
          f" of {lp.get('ticks')} ticks, {lp.get('rate_hz')} Hz")
    if args.setpoint:
        te = summary["tracking_error_deg_final"]
        print(f"   setpoints          {len(sp_sent)} of {len(args.setpoint)} put; final "
              f"{summary['setpoint_final']}, tracking error "
              f"{'-' if te is None else f'{te:.2f} deg'}; "
              f"{len(summary['setpoints_refused'])} refused")
    print(f"   files              {out / 'report.png'}, {tlog}, {truth_csv}, "
          f"{out / 'summary.json'}")
    if spec.is_sensor:          # a sensor fault: named as that sensor, never as a surface
        named = summary["isolated_sensor"] == spec.sensor and not summary["isolated_actuator"]
    else:
        named = summary["isolated_actuator"] == spec.actuator
    ok = bool(det) and named and not early
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
