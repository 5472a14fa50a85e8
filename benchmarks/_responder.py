"""The floor of a Python MAVLink loop: a trivial responder in place of ``ftc-service``.

    python -m benchmarks._responder --port PORT [--rate HZ] [--asyncio]

Binds 127.0.0.1:PORT (like ``ftc-service --mavlink udpin:...``), decodes every datagram with
pymavlink (robust parsing, both frames of a sample), and answers every AOA_SSA with a
HIL_ACTUATOR_CONTROLS (zero surfaces) stamped with its ``time_usec``. No maths, no asyncio, no
Zenoh: what is left of the loop's latency is the pymavlink codec, the kernel and scheduling.
``--asyncio``: the same answer from an asyncio ``DatagramProtocol`` on the default event loop
(the service's), so the difference to the blocking loop is the event loop's cost (epoll
wake-up, ``_run_once``, the transport's read path). Prints ``ready`` once bound; exits on
SIGTERM.

With ``--rate``, its own counter, the service's (``ftc-service``'s ``missed``, status
``loop.missed``): an answer is **missed** when it left more than one period (``1 / --rate``)
after its sample's datagram reached the host, by the kernel's receive time
(:func:`ftc_mavlink.rxtime.rx_age_ns`, read right after the answer's ``sendto``). The exit line

    answered N, missed M, latency p50 A p99 B max C us, unstamped U

gives the count and the host-side latency (kernel receive -> answer sent) over every answer,
as the service's exit line does (``missed``, ``latency p50 / p99``), so ``bench_loop`` prints
the service and both floors on one counter. Without ``--rate`` (``bench_lockstep``,
``bench_startup``: the bare loop's CPU) nothing is counted: ``answered N``.
"""
from __future__ import annotations

import argparse
import array
import asyncio
import os
import signal
import socket
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from ftc_mavlink.rxtime import rx_age_ns  # noqa: E402


class Counter:
    """Answers, those missed (kernel receive -> sent > one period) and their latencies (us)."""

    def __init__(self, rate_hz: float | None) -> None:
        self.period_ns = 1e9 / rate_hz if rate_hz else None
        self.answered = 0
        self.missed = 0
        self.unstamped = 0          # answers whose datagram had no kernel receive time
        self.lat_us = array.array("d")

    def sent(self, fd: int) -> None:
        """An answer has just left for the datagram last read from ``fd``."""
        self.answered += 1
        if self.period_ns is None:
            return
        age = rx_age_ns(fd)
        if age is None:
            self.unstamped += 1
            return
        self.lat_us.append(age * 1e-3)
        if age > self.period_ns:
            self.missed += 1

    def line(self) -> str:
        if self.period_ns is None:
            return f"answered {self.answered}"
        lat = sorted(self.lat_us)

        def q(p: float) -> str:
            return f"{lat[min(len(lat) - 1, int(p / 100 * len(lat)))]:.1f}" if lat else "None"
        return (f"answered {self.answered}, missed {self.missed}, latency p50 {q(50)} p99 "
                f"{q(99)} max {lat[-1] if lat else float('nan'):.1f} us, unstamped "
                f"{self.unstamped}")


def _asyncio_main(port: int, count: Counter) -> int:
    """The responder as an asyncio DatagramProtocol on the default (epoll) event loop."""
    parser = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    parser.robust_parsing = True
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    controls = [0.0] * 16
    fd = [-1]

    class Answer(asyncio.DatagramProtocol):
        def connection_made(self, transport):
            self.transport = transport
            fd[0] = transport.get_extra_info("socket").fileno()
            if count.period_ns is not None:
                rx_age_ns(fd[0])    # (turns the kernel's receive timestamps on)

        def datagram_received(self, data, addr):
            for m in parser.parse_buffer(data) or ():
                if m.get_type() == "AOA_SSA":
                    self.transport.sendto(codec.hil_actuator_controls_encode(
                        m.time_usec, controls, 0, 0).pack(codec), addr)
                    count.sent(fd[0])

    async def run() -> None:
        loop = asyncio.get_running_loop()
        stop = loop.create_future()
        loop.add_signal_handler(signal.SIGTERM, stop.set_result, None)
        transport, _ = await loop.create_datagram_endpoint(Answer,
                                                           local_addr=("127.0.0.1", port))
        transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF,
                                                      1 << 20)
        print("ready", flush=True)
        await stop
        transport.close()

    asyncio.run(run())
    print(count.line(), flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--rate", type=float, default=None,
                    help="telemetry rate (Hz): count the answers later than 1 / rate after "
                         "the kernel's receive time (default: count nothing)")
    ap.add_argument("--asyncio", action="store_true",
                    help="answer from an asyncio DatagramProtocol (the service's event loop)")
    a = ap.parse_args(argv)
    count = Counter(a.rate)
    if a.asyncio:
        return _asyncio_main(a.port, count)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.bind(("127.0.0.1", a.port))
    sock.settimeout(0.2)
    fd = sock.fileno()
    if count.period_ns is not None:
        rx_age_ns(fd)               # (turns the kernel's receive timestamps on)
    parser = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    parser.robust_parsing = True
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    controls = [0.0] * 16
    print("ready", flush=True)
    while not stop:
        try:
            data, addr = sock.recvfrom(65536)
        except TimeoutError:
            continue
        except InterruptedError:
            continue
        for m in parser.parse_buffer(data) or ():
            if m.get_type() == "AOA_SSA":
                sock.sendto(codec.hil_actuator_controls_encode(m.time_usec, controls, 0, 0)
                            .pack(codec), addr)
                count.sent(fd)
    print(count.line(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
