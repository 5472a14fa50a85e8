"""The simulator's drivers: a :class:`~sim_bridge.vehicle.Vehicle` and its
:class:`~sim_bridge.adapter.MavlinkAdapter` over UDP, in real time or lockstep (asyncio).

The vehicle (physics, faults, failsafe, command holding) and the adapter (MAVLink <-> vehicle
calls) are sans-IO; this module owns the socket, the clock, the tlog and the truth file.

Timing (docs/DESIGN.md): sample k is at t_k = k / rate and reports the state at t_k; the plant
then integrates [t_k, t_k+1) in ``physics_substeps`` sub-steps of h = T / substeps.

* **Real time**: paced by the wall clock (``loop.time()``); sim time = wall time since start.
  Period k is integrated when its end is due; a command (or an injected fault) that arrived at sim
  time a applies from the first sub-step starting at or after a, the previous one holding until
  then. Lateness of every sample against its deadline is measured; a sample sent more than one
  period late is an *overrun*. If the loop falls more than max(1 s, 50 periods) behind it
  re-anchors its clock (a *slip*, logged) instead of bursting.
* **Lockstep**: after sending sample k the simulator waits for the HIL_ACTUATOR_CONTROLS (or
  SET_ACTUATOR_CONTROL_TARGET) stamped with sample k's time_usec, then integrates period k with it.
  While it waits it heartbeats, re-sends sample k at each heartbeat (so a late-starting peer can
  pick it up) and logs that it waits every ``sim.lockstep_wait_log_s``.

Airframes (``SimOptions.airframe``, INTERFACES.md "Airframes"): ``thesis`` (or a TOML ``[model]``)
flies the linear plant; ``aerosonde``, ``jsbsim:MODEL`` or an airframe file fly JSBSim
(``sim_bridge.plants``), trimmed level at the fixed home with their own longitudinal autopilot,
``turbulence`` / ``wind_ne_m_s`` in the atmosphere and ``dispersion`` in the aircraft file.
Commands are normalised over :func:`aerosonde.airframe.command_limits_rad` (the service uses the
same function).
"""
from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .adapter import BUNDLE_SAMPLE, MAV_CMD_INJECT_FAILURE, MavlinkAdapter, Stats
from .link import UdpLink, parse_url
from .mav import Codec
from .plants import JSBSimVehiclePlant
from .recording import TlogWriter, TruthWriter
from .vehicle import (
    ACT_NAMES,
    FAILURE_TYPES,
    FAILURE_UNIT_SYSTEM_SERVO,
    Vehicle,
    VehicleOptions,
)

__all__ = [
    "ACT_NAMES",
    "BUNDLE_SAMPLE",
    "FAILURE_TYPES",
    "FAILURE_UNIT_SYSTEM_SERVO",
    "MAV_CMD_INJECT_FAILURE",
    "SimOptions",
    "Simulator",
    "Stats",
    "build_vehicle",
    "format_summary",
    "new_event_loop",
    "run_simulator",
]

log = logging.getLogger("sim_bridge.sim")


@dataclass
class SimOptions:
    mavlink: str = "udpout:127.0.0.1:14540"
    rate_hz: float = 100.0
    duration: float | None = None
    seed: int = 0
    lockstep: bool = False
    noise: bool = True
    dispersion: float = 0.0        # plant != model, seeded by `seed` (INTERFACES.md)
    faults: Sequence = ()          # config.FaultSpec, in addition to cfg.sim.faults
    tlog: str | None = None
    truth: str | None = None
    airframe: str = "thesis"       # thesis | aerosonde | jsbsim:MODEL | FILE.toml
    turbulence: str = "none"       # JSBSim airframes: none | light | moderate | severe
    wind_ne_m_s: tuple[float, float] = (0.0, 0.0)   # JSBSim airframes: steady wind N, E m/s


def _pct(values, q) -> float:
    if not values:
        return float("nan")
    return float(np.percentile(np.fromiter(values, float, len(values)), q))


def new_event_loop() -> asyncio.AbstractEventLoop:
    """An event loop with microsecond timer resolution.

    The default epoll selector rounds timeouts up to whole milliseconds, which makes pacing above
    ~500 Hz jittery; ``select()`` takes microseconds (fine for our one or two sockets).
    """
    import selectors
    return asyncio.SelectorEventLoop(selectors.SelectSelector())


def build_vehicle(cfg, opts: SimOptions, truth=None) -> tuple[Vehicle, str]:
    """The vehicle ``opts`` asks for, and a one-line description of its plant.

    Raises ``aerosonde.airframe.AirframeError`` (one line naming the cause) for an airframe that
    cannot be flown (unknown, does not load, does not trim)."""
    from aerosonde.airframe import command_limits_rad, linear_airframe_config, resolve
    from config import parse_fault_spec

    from .plants import LinearPlant
    specs = [parse_fault_spec(s) for s in cfg.sim.faults] + list(opts.faults)
    rate = float(opts.rate_hz)
    af = resolve(opts.airframe)
    if not af.is_jsbsim:
        cfg = linear_airframe_config(cfg, af)
        plant = LinearPlant.from_config(cfg, rate, opts.seed, noise=opts.noise,
                                        dispersion=opts.dispersion)
        vopts = VehicleOptions.from_config(cfg, rate, opts.lockstep)
        return Vehicle(plant, vopts, specs, truth), f"airframe {af.name} (linear)"
    from aerosonde.jsbsim_plant import JSBSimPlant, PlantOptions
    N = int(cfg.sim.physics_substeps)
    popts = PlantOptions.at_sample_rate(rate, N, turbulence=opts.turbulence,
                                        wind_ne_m_s=opts.wind_ne_m_s,
                                        dispersion=opts.dispersion, seed=opts.seed)
    phys = popts.physics_rate_hz
    jp = JSBSimPlant(af, popts)
    nominal = jp if not opts.dispersion else None
    limits = command_limits_rad(af, cfg.actuators.limit_rad,
                                trim=None if nominal is None else nominal.trim,
                                maps=None if nominal is None else nominal.maps)
    std = cfg.sensor_noise.std if opts.noise else None
    jplant = JSBSimVehiclePlant(jp, N, std, opts.seed)
    vopts = VehicleOptions.from_config(cfg, rate, opts.lockstep, limits_rad=limits)
    tp = jp.trim
    desc = (f"airframe {af.name} (JSBSim, trimmed at {tp.airspeed_m_s:g} m/s, "
            f"{tp.altitude_m:g} m, alpha {tp.alpha_rad:.4f} rad, throttle "
            f"{tp.throttle_norm:.3f}; physics {phys:g} Hz; turbulence {opts.turbulence}, wind "
            f"N,E {opts.wind_ne_m_s[0]:g},{opts.wind_ne_m_s[1]:g} m/s, dispersion "
            f"{opts.dispersion:g}; command limits {limits[0]:.4f}, {limits[1]:.4f} rad)")
    return Vehicle(jplant, vopts, specs, truth), desc


def _resolve(fut: asyncio.Future, value: object) -> None:
    """Give ``fut`` its result unless it has one (a timer's callback)."""
    if not fut.done():
        fut.set_result(value)


class _Port:
    """The adapter's port onto the UDP link and the tlog."""

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim

    def send(self, datagram: bytes) -> None:
        if self.sim.link is not None:
            self.sim.link.send(datagram)

    def record(self, packet: bytes) -> None:
        if self.sim.tlog is not None:
            self.sim.tlog.write(packet)

    def set_peer(self, addr) -> bool:
        return self.sim.link is not None and self.sim.link.set_peer(addr)


class _TruthProxy:
    """The vehicle's truth sink: the driver's writer once it is open."""

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim

    def write(self, *row) -> None:
        if self.sim.truth is not None:
            self.sim.truth.write(*row)


class Simulator:
    """One simulator run: the vehicle, its MAVLink adapter, the UDP link and the driver loops."""

    def __init__(self, cfg, opts: SimOptions) -> None:
        self.cfg = cfg
        self.opts = opts
        self.endpoint = parse_url(opts.mavlink)
        self.rate = float(opts.rate_hz)
        self.T = 1.0 / self.rate
        self.K = None if opts.duration is None else int(round(opts.duration * self.rate))
        self.tlog: TlogWriter | None = None
        self.truth: TruthWriter | None = None
        self.vehicle, self.plant_desc = build_vehicle(cfg, opts, _TruthProxy(self))
        self.N = self.vehicle.N
        self.h = self.vehicle.h
        self.limits = self.vehicle.limits
        self.sysid = cfg.mavlink.system_id
        self.compid = cfg.mavlink.vehicle_component
        self.codec = Codec.from_config(cfg.mavlink, self.compid)   # signing per [mavlink]
        self.wait_log_s = float(cfg.sim.lockstep_wait_log_s)
        self.hb_period = 1.0 / float(cfg.mavlink.heartbeat_hz)
        self.adapter = MavlinkAdapter(self.vehicle, self.codec, self.sysid, self.compid,
                                      _Port(self), opts.lockstep,
                                      nav=isinstance(self.vehicle.plant, JSBSimVehiclePlant),
                                      on_answer=self._answer)
        self.stats: Stats = self.adapter.stats
        plant = self.vehicle.plant      # a JSBSim aircraft can crash (``_fly``)
        self._crashable = plant if isinstance(plant, JSBSimVehiclePlant) else None
        self.crashed = False
        self.t0 = 0.0
        self.loop: asyncio.AbstractEventLoop | None = None
        self.link: UdpLink | None = None
        self._stop = False
        self._answered = False
        self._answer_fut: asyncio.Future | None = None
        self._advances = 0
        self.wall_start = 0.0
        self.wall_elapsed = 0.0
        self.cpu_start = 0.0
        self.cpu_elapsed = 0.0

    # ================================================================== helpers
    @property
    def k(self) -> int:
        return self.vehicle.k

    def stamp_usec(self, k: int) -> int:
        return self.vehicle.stamp_usec(k)

    def t_of(self, k: int) -> float:
        return k / self.rate

    def sim_now(self, t_loop: float) -> float:
        """Sim time of a loop-clock instant (lockstep: sim time is frozen at t_k while waiting)."""
        if self.opts.lockstep:
            return self.t_of(self.vehicle.k)
        return t_loop - self.t0

    def request_stop(self) -> None:
        self._stop = True
        fut = self._answer_fut
        if fut is not None and not fut.done():
            fut.set_result(False)

    def _answer(self) -> None:
        self._answered = True
        fut = self._answer_fut
        if fut is not None and not fut.done():
            fut.set_result(True)

    def on_datagram(self, data: bytes, addr, t_recv: float) -> None:
        self.adapter.on_datagram(data, addr, self.sim_now(t_recv))

    def _send_sample(self, k: int) -> None:
        """Send the vehicle's latest sample (sample k) and what it has to tell."""
        self.adapter.send_notices()
        if self.vehicle.sample is not None:       # (set from the first period on)
            self.adapter.send_sample(self.vehicle.sample)

    def _fly(self) -> int:
        """Integrate the pending period; returns the new sample's index. A JSBSim aircraft
        that has hit the terrain (or whose state is no longer finite) ends the run."""
        self.vehicle.fly_period()
        self._advances += 1
        if self._crashable is not None and self._crashable.crashed and not self._stop:
            log.error("t=%.3f s: the aircraft is below the terrain (or its state is not "
                      "finite); stopping the simulation", self.vehicle.t_s)
            self.crashed = True
            self._stop = True
        return self.vehicle.k

    # ================================================================== loops
    async def _heartbeat_loop(self) -> None:
        seen = -1
        while True:
            self.adapter.send_heartbeat()
            if self.opts.lockstep and self._advances == seen:
                self.adapter.send_pending_sample()  # re-send sample k for a late peer
            seen = self._advances
            await asyncio.sleep(self.hb_period)

    async def _run_realtime(self) -> None:
        loop = asyncio.get_running_loop()     # (self.loop, set by run)
        T = self.T
        self.t0 = loop.time()
        self.vehicle.start()
        self._send_sample(0)
        self.stats.lateness.append(0.0)
        k = 0
        busy = 0
        max_lag = max(1.0, 50 * T)
        while not self._stop and (self.K is None or k < self.K):
            deadline = self.t0 + (k + 1) * T
            now = loop.time()
            if now < deadline:
                await asyncio.sleep(deadline - now)
                busy = 0
            else:
                busy += 1
                if busy >= 8:  # behind: still let datagrams in now and then
                    await asyncio.sleep(0)
                    busy = 0
            if self._stop:
                break
            lag = loop.time() - deadline
            if lag > max_lag:
                self.stats.slips += 1
                log.warning("real time: %.3f s behind at t=%.3f s; re-anchoring the clock "
                            "(sim time no longer equals wall time)", lag, self.t_of(k + 1))
                self.t0 += lag
                self.vehicle.shift_pending(lag)
            k = self._fly()
            self._send_sample(k)
            late = loop.time() - (self.t0 + k * T)
            self.stats.lateness.append(late)
            if late > T:
                self.stats.overruns += 1
        self.vehicle.finish()

    async def _run_lockstep(self) -> None:
        loop = asyncio.get_running_loop()     # (self.loop, set by run)
        self.t0 = loop.time()
        k = 0
        self._answered = False
        self.vehicle.start()
        self._send_sample(0)
        while not self._stop and (self.K is None or k < self.K):
            waited = 0.0
            while not self._answered and not self._stop:
                fut = loop.create_future()
                self._answer_fut = fut
                handle = loop.call_later(self.wait_log_s, _resolve, fut, False)
                await fut
                handle.cancel()
                self._answer_fut = None
                if not self._answered and not self._stop:
                    waited += self.wait_log_s
                    log.info("lockstep: waiting %.1f s for HIL_ACTUATOR_CONTROLS with "
                             "time_usec=%d (sample %d, t=%.4f s)", waited, self.stamp_usec(k),
                             k, self.t_of(k))
            if self._stop:
                break
            k = self._fly()
            self._answered = False
            self._send_sample(k)
        self.vehicle.finish()

    async def run(self) -> dict:
        self.loop = asyncio.get_running_loop()
        self.link = UdpLink(self.endpoint, self.on_datagram)
        await self.link.open()
        if self.opts.tlog:
            self.tlog = TlogWriter(self.opts.tlog)
        if self.opts.truth:
            p = self.vehicle.plant
            self.truth = TruthWriter(self.opts.truth, p.state_names, p.disturbance_names)
        log.info("ftc-sim: %s, %g Hz telemetry, %d physics sub-steps (h = %.6g s), seed %d, "
                 "noise %s, duration %s, %d scheduled fault(s); %s",
                 "lockstep" if self.opts.lockstep else "real time", self.rate, self.N, self.h,
                 self.opts.seed, "on" if self.opts.noise else "off",
                 "unbounded" if self.K is None else f"{self.K / self.rate:g} s",
                 len(self.vehicle.schedule), self.plant_desc)
        self.wall_start = time.perf_counter()
        self.cpu_start = time.thread_time()
        hb = asyncio.ensure_future(self._heartbeat_loop())
        try:
            if self.opts.lockstep:
                await self._run_lockstep()
            else:
                await self._run_realtime()
        finally:
            self.wall_elapsed = time.perf_counter() - self.wall_start
            self.cpu_elapsed = time.thread_time() - self.cpu_start
            hb.cancel()
            try:
                await hb
            except asyncio.CancelledError:
                pass
            await asyncio.sleep(0)  # let the last sends go out
            self.link.close()
            self.codec.close()            # last save of the signing timestamps
            if self.tlog is not None:
                self.tlog.close()
            if self.truth is not None:
                self.truth.close()
        return self.summary()

    # ================================================================== reporting
    def summary(self) -> dict:
        st = self.stats
        v = self.vehicle
        sim_t = self.t_of(v.k)
        tx = dict(self.link.tx_dropped) if self.link else {}
        return {
            "mode": "lockstep" if self.opts.lockstep else "realtime",
            "airframe": self.opts.airframe,
            "crashed": self.crashed,
            "rate_hz": self.rate,
            "sim_time_s": sim_t,
            "wall_time_s": self.wall_elapsed,
            "speedup": sim_t / self.wall_elapsed if self.wall_elapsed > 0 else float("nan"),
            "cpu_time_s": self.cpu_elapsed,
            "cpu_us_per_sample": 1e6 * self.cpu_elapsed / max(st.samples_sent, 1),
            "samples_sent": st.samples_sent,
            "commands": dict(st.commands),
            "dropped": dict(st.dropped),
            "ignored": dict(st.ignored),
            "heartbeats_in": st.heartbeats,
            "rx_datagrams": self.link.rx_datagrams if self.link else 0,
            "tx_dropped": tx,
            "overruns": st.overruns,
            "slips": st.slips,
            "lateness_p50_ms": _pct(st.lateness, 50) * 1e3,
            "lateness_p99_ms": _pct(st.lateness, 99) * 1e3,
            "lateness_max_ms": (max(st.lateness) * 1e3) if st.lateness else float("nan"),
            "cmd_latency_p50_ms": _pct(st.cmd_latency, 50) * 1e3,
            "failsafe_engaged": v.failsafe_engaged,
            "fault_onsets": v.fault_onsets,
            "fault_clears": v.fault_clears,
            "injections": dict(st.injections),
        }


def format_summary(s: dict) -> str:
    def kv(d):
        return " ".join(f"{k}={v}" for k, v in sorted(d.items())) if d else "none"
    line = (f"ftc-sim summary: {s['mode']} {s['rate_hz']:g} Hz, sim {s['sim_time_s']:.3f} s in "
            f"{s['wall_time_s']:.3f} s wall (x{s['speedup']:.2f}); samples sent "
            f"{s['samples_sent']}; commands received {sum(s['commands'].values())} "
            f"({kv(s['commands'])}); dropped packets: {kv(s['dropped'])}")
    if s["mode"] == "realtime":
        line += (f"; overruns {s['overruns']} (lateness p50 {s['lateness_p50_ms']:.3f} ms, "
                 f"p99 {s['lateness_p99_ms']:.3f} ms, max {s['lateness_max_ms']:.3f} ms), "
                 f"slips {s['slips']}; command latency p50 "
                 + ("n/a" if math.isnan(s["cmd_latency_p50_ms"])
                    else f"{s['cmd_latency_p50_ms']:.3f} ms"))
    else:
        line += "; overruns n/a (lockstep)"
    line += (f"; cpu {s['cpu_us_per_sample']:.0f} us/sample"
             f"; tx dropped: {kv(s['tx_dropped'])}; failsafe engaged {s['failsafe_engaged']}x; "
             f"fault onsets {s['fault_onsets']}, clears {s['fault_clears']}")
    return line


def run_simulator(cfg, opts: SimOptions, *, install_signals: bool = False,
                  started=None, stopper=None) -> dict:
    """Run to completion on a fresh microsecond-resolution event loop; returns the summary.

    ``started(sim)`` is called once the link is open (tests use it to learn the port);
    ``stopper`` receives a thread-safe callable that stops the run.
    """
    sim = Simulator(cfg, opts)
    loop = new_event_loop()
    try:
        asyncio.set_event_loop(loop)
        if install_signals:
            import signal
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.add_signal_handler(sig, sim.request_stop)
                except (NotImplementedError, RuntimeError, ValueError):
                    pass
        if stopper is not None:
            stopper(lambda: loop.call_soon_threadsafe(sim.request_stop))

        async def main():
            task = asyncio.ensure_future(sim.run())
            if started is not None:
                while sim.link is None or sim.link.transport is None:
                    if task.done():
                        break
                    await asyncio.sleep(0.001)
                if not task.done():
                    started(sim)
            return await task

        return loop.run_until_complete(main())
    finally:
        try:
            loop.run_until_complete(loop.shutdown_asyncgens())
        finally:
            asyncio.set_event_loop(None)
            loop.close()
