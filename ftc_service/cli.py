"""``ftc-service``: the FTC supervisory service (flags in INTERFACES.md).

    ftc-service [--config FILE] [--airframe NAME|FILE] [--mavlink URL] [--vehicle ID]
                [--zenoh-listen EP] [--zenoh-connect EP ...] [--duration S] [--lockstep]

Bad input exits with status 2 and one line naming the flag or config key.

The core's implementation is chosen and its compiled kernel loaded (from numba's cache;
``FTC_KERNEL``, ``ftc_service.core.backend``) in a thread -- with ``FTC_KERNEL`` auto once the
first core is built, which flies on the numpy reference until the kernel is in: one log line says
which, and no compilation happens in the loop.
"""
from __future__ import annotations

# Single-threaded BLAS (the core's matrices are tiny; worker threads only add jitter to the
# tick) is set by ftc_service/__init__.py, which runs before this module, before numpy loads.
import argparse
import asyncio
import logging
import logging.handlers
import queue
import re
import signal
import sys
import threading
import time

import config
from config.arguments import positive_seconds

__all__ = ["main", "build_parser", "setup_logging", "OneLineParser", "check_vehicle"]

PROG = "ftc-service"
VEHICLE_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports bad input as one line (``prog: error: ...``) and exits 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def check_vehicle(txt: str) -> str:
    if not VEHICLE_RE.match(txt):
        raise argparse.ArgumentTypeError(
            f"{txt!r} is not a valid vehicle id (letters, digits, '_', '-', '.')")
    return txt


def _url(txt: str):
    from .link import parse_url
    try:
        return parse_url(txt)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _airframe(txt: str) -> str:
    from aerosonde.airframe import AirframeError, resolve
    try:
        resolve(txt)
    except AirframeError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return txt


def _endpoint(txt: str) -> str:
    from .bus import check_endpoint
    try:
        return check_endpoint(txt)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> OneLineParser:
    p = OneLineParser(prog=PROG, description="Fault-tolerant flight-control supervisor: MAVLink "
                      "telemetry in, surface commands out, status and alerts on Zenoh.")
    p.add_argument("--config", metavar="FILE", help="TOML laid over the packaged defaults")
    p.add_argument("--airframe", metavar="NAME|FILE", type=_airframe, default="thesis",
                   help="thesis (default) | aerosonde | jsbsim:MODEL | FILE.toml: design on its "
                        "lateral trim linearisation (the simulator's --airframe)")
    p.add_argument("--mavlink", metavar="URL", type=_url, default=_url("udpin:127.0.0.1:14540"),
                   help="udpin:HOST:PORT (bind, reply to the sender) or udpout:HOST:PORT "
                        "(default udpin:127.0.0.1:14540)")
    p.add_argument("--vehicle", metavar="ID", type=check_vehicle,
                   help="vehicle id in the Zenoh keys (default uav<system_id>)")
    p.add_argument("--zenoh-listen", metavar="ENDPOINT", type=_endpoint, action="append",
                   help="Zenoh endpoint to listen on (default from config zenoh.listen, "
                        "tcp/127.0.0.1:7447); repeatable")
    p.add_argument("--zenoh-connect", metavar="ENDPOINT", type=_endpoint, action="append",
                   help="Zenoh endpoint to connect to; repeatable")
    p.add_argument("--duration", metavar="S", type=positive_seconds,
                   help="stop after S seconds of vehicle time")
    p.add_argument("--lockstep", action="store_true",
                   help="set flags bit 0 (lockstep) in HIL_ACTUATOR_CONTROLS; hold the sample "
                        "that arrives while the design is being computed")
    p.add_argument("--log-level", default="INFO", type=str.upper,
                   choices=["DEBUG", "INFO", "WARNING", "ERROR"], help="default INFO")
    return p


def setup_logging(level: str, prog: str) -> logging.handlers.QueueListener:
    """Log through a queue: the loop only enqueues; a listener thread writes stderr."""
    q: queue.SimpleQueue = queue.SimpleQueue()
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"%(asctime)s {prog} %(levelname)s %(name)s: "
                                           "%(message)s"))
    listener = logging.handlers.QueueListener(q, handler)
    root = logging.getLogger()
    root.handlers[:] = [logging.handlers.QueueHandler(q)]
    root.setLevel(level)
    listener.start()
    return listener


KERNEL_LOAD_SWITCH_INTERVAL_S = 0.0005   # sys.setswitchinterval while the kernel loads


def _load_kernel() -> None:
    """Load the core's implementation (``ftc_service.core.backend.load``) and log the one line
    saying which (in its own thread). While numba imports and loads the kernel (mostly under
    the GIL) the interpreter's switch interval is shortened to
    :data:`KERNEL_LOAD_SWITCH_INTERVAL_S`, so a loop thread already answering (neutral commands)
    waits at most about that for the GIL. With ``FTC_KERNEL=numba`` and no kernel the error is
    logged here and the design fails with it (the service stops, status 2)."""
    from .core import backend
    log = logging.getLogger("ftc_service.cli")
    t0 = time.monotonic()
    old = sys.getswitchinterval()
    sys.setswitchinterval(min(old, KERNEL_LOAD_SWITCH_INTERVAL_S))
    try:
        status = backend.load()
    except Exception as exc:
        log.error("core kernel: FTC_KERNEL=numba, and the compiled kernel does not load: %s: %s",
                  type(exc).__name__, str(exc).splitlines()[0] if str(exc) else "")
        return
    finally:
        sys.setswitchinterval(old)
    log.info("%s, %.2f s", status.line, time.monotonic() - t0)


def _start_kernel_load() -> None:
    """The core's implementation (``ftc_service.core.backend``), loaded in a thread beside the
    rest of the start-up; the first core waits for it. (``backend.load_when_needed``, the load
    deferred until the first core has stepped with the numpy reference flying meanwhile, cut
    the start-up by the kernel's ~0.5 s of CPU but made a 100 Hz loop under load miss ticks
    while the kernel loaded beside it: tests/test_zenoh_failures.py failed 3 runs in 4.)"""
    threading.Thread(target=_load_kernel, name="kernel-load", daemon=True).start()


def _switch_interval(us: float) -> None:
    """``[service] switch_interval_us``: the interpreter's switch interval for the process (0:
    Python's, 5 ms), set before any thread starts (the kernel load shortens it further while
    it runs and then restores this one). It bounds how long a thread that wants the GIL waits
    for one that holds it: the loop's tick waits on the bus thread serialising a status
    (~0.3 ms of the GIL, 10 times a second) for up to this, or until that work is done
    (issue 13: ``python -m benchmarks.bench_loop --trace-dir DIR`` attributes such misses to
    ``bus_thread``)."""
    if us:
        sys.setswitchinterval(us * 1e-6)
        # debug: set before the config's other keys are checked, so an info line here would
        # precede every one-line config error (tests/test_zenoh_access.py)
        logging.getLogger("ftc_service.cli").debug(
            "interpreter switch interval %g us ([service] switch_interval_us)", us)


def _sigterm(signum, frame):
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config.load(args.config)
    except config.ConfigError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    vehicle = args.vehicle or f"uav{cfg.mavlink.system_id}"
    listen = args.zenoh_listen or list(cfg.zenoh.listen)
    connect = args.zenoh_connect or list(cfg.zenoh.connect)

    # Until the loop installs its own handlers, SIGTERM unwinds through the finally blocks.
    signal.signal(signal.SIGTERM, _sigterm)
    listener = setup_logging(args.log_level, PROG)
    _switch_interval(cfg.service.switch_interval_us)
    _start_kernel_load()
    from .bus import Bus, BusError
    from .service import FatalError, Service
    bus = Bus(vehicle, listen=listen, connect=connect, key_prefix=cfg.zenoh.key_prefix,
              alert_history=cfg.service.alert_history)
    rc = 0
    try:
        # the service opens the bus (after its UDP endpoint); no fork after this point
        svc = Service(cfg, args.mavlink, vehicle, lockstep=args.lockstep,
                      duration_s=args.duration, bus=bus, airframe=args.airframe)
        rc = asyncio.run(svc.run())
    except (BusError, FatalError, config.ConfigError) as exc:
        listener.stop()
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        rc = 2
    except KeyboardInterrupt:
        rc = 0
    finally:
        bus.close()
        try:
            listener.stop()
        except Exception:
            pass
    return rc


if __name__ == "__main__":
    sys.exit(main())
