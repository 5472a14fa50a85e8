"""asyncio UDP endpoint for the simulator (a ``DatagramProtocol``; no blocking reads).

URL forms (pymavlink style; parsed by :func:`ftc_mavlink.parse_url`, shared with the service):

* ``udpout:HOST:PORT`` -- send to HOST:PORT from an ephemeral local socket; replies are received
  on that same socket (it is not connected, so they may come from any address).
* ``udpin:HOST:PORT`` (alias ``udp:``) -- bind HOST:PORT and send to the last peer the owner
  accepted (see :meth:`UdpLink.set_peer`); nothing is sent before a peer is known.

Receive errors and send errors are counted, never raised.
"""
from __future__ import annotations

import asyncio
import logging
import socket
from collections.abc import Callable
from typing import Any

from ftc_mavlink import Endpoint, parse_url

__all__ = ["Endpoint", "parse_url", "UdpLink"]

log = logging.getLogger("sim_bridge.link")

MAX_WRITE_BUFFER = 1 << 18  # bytes queued in the transport before we drop outgoing packets


class UdpLink(asyncio.DatagramProtocol):
    """One UDP socket. ``on_datagram(data, addr, t_recv)`` is called for each datagram."""

    def __init__(self, endpoint: Endpoint,
                 on_datagram: Callable[[bytes, tuple, float], None]) -> None:
        self.endpoint = endpoint
        self.on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None
        self.peer: tuple | None = None
        self.local: tuple | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.tx_packets = 0
        self.tx_bytes = 0
        self.tx_dropped: dict[str, int] = {}
        self.rx_datagrams = 0
        self.rx_errors = 0

    # ------------------------------------------------------------------ setup / teardown
    async def open(self) -> None:
        self.loop = asyncio.get_running_loop()
        ep = self.endpoint
        infos = await self.loop.getaddrinfo(ep.host, ep.port, type=socket.SOCK_DGRAM,
                                            proto=socket.IPPROTO_UDP)
        if not infos:
            raise OSError(f"cannot resolve {ep.host!r}")
        family, _, _, _, addr = infos[0]
        local: Any                      # (host, port), or (host, port, flow, scope) for IPv6
        if ep.mode == "udpout":
            local = ("::", 0) if family == socket.AF_INET6 else ("0.0.0.0", 0)
            self.peer = addr
        else:
            local = addr
        self.transport, _ = await self.loop.create_datagram_endpoint(
            lambda: self, local_addr=local, family=family)
        sock = self.transport.get_extra_info("socket")
        try:  # room for bursts at high telemetry rates
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        except OSError:
            pass
        self.local = self.transport.get_extra_info("sockname")
        log.info("link %s open (local %s, peer %s)", ep, self._fmt(self.local),
                 self._fmt(self.peer) if self.peer else "none yet")

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None

    @staticmethod
    def _fmt(addr) -> str:
        return f"{addr[0]}:{addr[1]}" if addr else "?"

    # ------------------------------------------------------------------ protocol callbacks
    def connection_made(self, transport) -> None:  # pragma: no cover - trivial
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self.rx_datagrams += 1
        t = self.loop.time() if self.loop is not None else 0.0
        try:
            self.on_datagram(data, addr, t)
        except Exception:  # a bug in a handler must not kill the link
            log.exception("error handling a datagram from %s", self._fmt(addr))

    def error_received(self, exc: Exception) -> None:
        self.rx_errors += 1
        log.debug("socket error: %s", exc)

    # ------------------------------------------------------------------ sending
    def set_peer(self, addr) -> bool:
        """udpin: reply to ``addr`` from now on (logged); True when the peer changed."""
        if self.endpoint.mode == "udpin" and addr != self.peer:
            log.info("link peer is now %s", self._fmt(addr))
            self.peer = addr
            return True
        return False

    def _drop(self, why: str) -> None:
        self.tx_dropped[why] = self.tx_dropped.get(why, 0) + 1

    def send(self, data: bytes) -> bool:
        if self.transport is None:
            self._drop("closed")
            return False
        if self.peer is None:
            self._drop("no_peer")
            return False
        # selector datagram transports have it; asyncio's stubs declare it on WriteTransport only
        if self.transport.get_write_buffer_size() > MAX_WRITE_BUFFER:  # type: ignore[attr-defined]
            self._drop("backpressure")
            return False
        try:
            self.transport.sendto(data, self.peer)
        except OSError:
            self._drop("os_error")
            return False
        self.tx_packets += 1
        self.tx_bytes += len(data)
        return True
