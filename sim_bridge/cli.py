"""``ftc-sim``: command line of the bundled Aerosonde lateral simulator (INTERFACES.md)."""
from __future__ import annotations

import argparse
import logging
import sys

from config.arguments import fraction, non_negative_int, positive, positive_seconds, wind_ne
from config.errors import FtcError

__all__ = ["main", "build_parser", "parse_options"]

DEFAULT_URL = "udpout:127.0.0.1:14540"


class _OneLineParser(argparse.ArgumentParser):
    """argparse that reports bad input as one line naming the flag, exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


class UsageError(FtcError):
    """A bad command-line flag (the message names it); ``main`` prints it and exits 2."""


def build_parser() -> argparse.ArgumentParser:
    p = _OneLineParser(
        prog="ftc-sim",
        description="SITL-style Aerosonde lateral simulator speaking MAVLink 2 over UDP.")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="TOML configuration laid over the packaged default.toml")
    p.add_argument("--mavlink", metavar="URL", default=DEFAULT_URL,
                   help=f"udpout:HOST:PORT or udpin:HOST:PORT (default {DEFAULT_URL})")
    p.add_argument("--rate", metavar="HZ", type=positive("Hz"), default=None,
                   help="telemetry rate in Hz (default: config sim.rate_hz, 100)")
    p.add_argument("--duration", metavar="S", type=positive_seconds, default=None,
                   help="stop after S seconds of simulated time (default: run until signalled)")
    p.add_argument("--seed", metavar="N", type=non_negative_int, default=None,
                   help="random seed (default: config sim.seed)")
    p.add_argument("--lockstep", action="store_true",
                   help="advance one period per command answering the last sample")
    p.add_argument("--no-noise", action="store_true",
                   help="disturbance and sensor noise off")
    p.add_argument("--airframe", metavar="NAME|FILE", default="thesis",
                   help="thesis (the linear model, default), aerosonde (JSBSim), jsbsim:MODEL "
                        "(an aircraft of JSBSim's data, e.g. jsbsim:c172p) or FILE.toml")
    p.add_argument("--turbulence", default="none",
                   choices=["none", "light", "moderate", "severe"],
                   help="MIL-F-8785C Dryden turbulence, seeded by --seed (JSBSim airframes)")
    p.add_argument("--wind", metavar="N,E", type=wind_ne, default=(0.0, 0.0),
                   help="steady wind, north and east components in m/s of the air's motion "
                        "(JSBSim airframes; default 0,0)")
    p.add_argument("--dispersion", metavar="FRAC", type=fraction, default=0.0,
                   help="fly a plant that is not the design model, drawn from --seed: thesis, "
                        "every nonzero entry of A and B times 1 + U(-FRAC, FRAC); JSBSim, every "
                        "aerodynamic coefficient likewise (default 0: none)")
    p.add_argument("--fault", metavar="SPEC", action="append", default=[],
                   help="ACTUATOR:KIND@T[:key=value,...] (aileron, rudder) or "
                        "SENSOR:KIND@T[:key=value] (beta, p, r, phi, psi: bias, drift, stuck); "
                        "repeatable, may overlap")
    p.add_argument("--tlog", metavar="FILE", default=None,
                   help="record every MAVLink packet in and out (pymavlink tlog)")
    p.add_argument("--truth", metavar="FILE", default=None,
                   help="write ground truth CSV (time, states, commands, deflections, faults)")
    p.add_argument("--rt-priority", metavar="N", type=int, default=None,
                   help="run under SCHED_FIFO priority N (1-99; needs root or CAP_SYS_NICE): "
                        "steadier pacing on a loaded machine; off by default")
    p.add_argument("--summary-json", metavar="FILE", default=None,
                   help="also write the exit summary as JSON (for scripts and benchmarks)")
    p.add_argument("--log-level", default="INFO",
                   choices=["DEBUG", "INFO", "WARNING", "ERROR"], help="logging level (INFO)")
    return p


def parse_options(argv):
    """(cfg, SimOptions, args) from the command line; raises UsageError with a one-line text."""
    from config import ConfigError, load, parse_fault_spec

    from .link import parse_url
    from .sim import SimOptions

    args = build_parser().parse_args(argv)
    try:
        cfg = load(args.config)
    except ConfigError as exc:
        raise UsageError(f"--config: {exc}") from None
    try:
        parse_url(args.mavlink)
    except ValueError as exc:
        raise UsageError(f"argument --mavlink: {exc}") from None
    faults = []
    for spec in args.fault:
        try:
            faults.append(parse_fault_spec(spec))
        except ValueError as exc:
            raise UsageError(f"argument --fault: {exc}") from None
    rate = args.rate if args.rate is not None else cfg.sim.rate_hz
    if rate > 10000:
        raise UsageError(f"argument --rate: {rate:g} Hz is above the 10000 Hz maximum")
    for flag in ("tlog", "truth", "summary_json"):
        path = getattr(args, flag)
        if path is not None:
            try:
                open(path, "ab").close()
            except OSError as exc:
                raise UsageError(f"argument --{flag.replace('_', '-')}: cannot write {path!r}: "
                                 f"{exc.strerror}") from None
    if args.rt_priority is not None and not (1 <= args.rt_priority <= 99):
        raise UsageError(f"argument --rt-priority: {args.rt_priority} is not in 1..99")
    from aerosonde.airframe import AirframeError, resolve
    try:
        af = resolve(args.airframe)
    except AirframeError as exc:
        raise UsageError(f"argument --airframe: {exc}") from None
    if not af.is_jsbsim:
        if args.turbulence != "none":
            raise UsageError(f"argument --turbulence: needs a JSBSim airframe (--airframe "
                             f"{args.airframe} is linear)")
        if args.wind != (0.0, 0.0):
            raise UsageError(f"argument --wind: needs a JSBSim airframe (--airframe "
                             f"{args.airframe} is linear)")
    opts = SimOptions(
        mavlink=args.mavlink, rate_hz=float(rate), duration=args.duration,
        seed=cfg.sim.seed if args.seed is None else args.seed, lockstep=args.lockstep,
        noise=not args.no_noise, dispersion=args.dispersion, faults=tuple(faults),
        tlog=args.tlog, truth=args.truth, airframe=args.airframe,
        turbulence=args.turbulence, wind_ne_m_s=tuple(args.wind))
    return cfg, opts, args


def main(argv=None) -> int:
    try:
        cfg, opts, args = parse_options(sys.argv[1:] if argv is None else argv)
    except UsageError as exc:
        print(f"ftc-sim: error: {exc}", file=sys.stderr)
        return 2
    logging.basicConfig(level=getattr(logging, args.log_level), stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from .sim import format_summary, run_simulator
    if args.rt_priority is not None:
        import os
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
            logging.getLogger("sim_bridge.cli").info("running under SCHED_FIFO priority %d",
                                                     args.rt_priority)
        except (OSError, AttributeError) as exc:
            logging.getLogger("sim_bridge.cli").warning(
                "--rt-priority %d not applied (%s); running with normal priority",
                args.rt_priority, exc)
    from aerosonde.airframe import AirframeError
    from config import ConfigError
    try:
        summary = run_simulator(cfg, opts, install_signals=True)
    except AirframeError as exc:              # does not load, does not trim, ...
        print(f"ftc-sim: error: --airframe: {exc}", file=sys.stderr)
        return 2
    except ConfigError as exc:                # e.g. the signing timestamp file
        print(f"ftc-sim: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"ftc-sim: error: --mavlink {opts.mavlink}: {exc}", file=sys.stderr)
        return 1
    print(format_summary(summary), flush=True)
    if args.summary_json:
        import json
        with open(args.summary_json, "w") as fh:
            json.dump(summary, fh, indent=1)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
