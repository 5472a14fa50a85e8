"""The floor of a Python MAVLink loop: a trivial responder in place of ``ftc-service``.

    python -m benchmarks._responder --port PORT [--asyncio]

Binds 127.0.0.1:PORT (like ``ftc-service --mavlink udpin:...``), decodes every datagram with
pymavlink (robust parsing, both frames of a sample), and answers every AOA_SSA with a
HIL_ACTUATOR_CONTROLS (zero surfaces) stamped with its ``time_usec``. No maths, no asyncio, no
Zenoh: what is left of the loop's latency is the pymavlink codec, the kernel and scheduling.
``--asyncio``: the same answer from an asyncio ``DatagramProtocol`` on the default event loop
(the service's), so the difference to the blocking loop is the event loop's cost (epoll
wake-up, ``_run_once``, the transport's read path). Prints ``ready`` once bound; exits on
SIGTERM.
"""
from __future__ import annotations

import argparse
import asyncio
import os
import signal
import socket
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402


def _asyncio_main(port: int) -> int:
    """The responder as an asyncio DatagramProtocol on the default (epoll) event loop."""
    parser = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    parser.robust_parsing = True
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    controls = [0.0] * 16
    answered = [0]

    class Answer(asyncio.DatagramProtocol):
        def connection_made(self, transport):
            self.transport = transport

        def datagram_received(self, data, addr):
            for m in parser.parse_buffer(data) or ():
                if m.get_type() == "AOA_SSA":
                    self.transport.sendto(codec.hil_actuator_controls_encode(
                        m.time_usec, controls, 0, 0).pack(codec), addr)
                    answered[0] += 1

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
    print(f"answered {answered[0]}", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--asyncio", action="store_true",
                    help="answer from an asyncio DatagramProtocol (the service's event loop)")
    a = ap.parse_args(argv)
    if a.asyncio:
        return _asyncio_main(a.port)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.bind(("127.0.0.1", a.port))
    sock.settimeout(0.2)
    parser = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    parser.robust_parsing = True
    codec = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    controls = [0.0] * 16
    answered = 0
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
                answered += 1
    print(f"answered {answered}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
