"""``udpin:`` / ``udpout:`` URLs (pymavlink forms) as both ends use them.

* ``udpout:HOST:PORT`` -- send to HOST:PORT from an ephemeral local socket; replies come back on
  that socket.
* ``udpin:HOST:PORT`` (alias ``udp:``) -- bind HOST:PORT, reply to the peer we accepted. Port 0
  (any free port) is allowed for ``udpin`` only.

IPv6 hosts may be bracketed: ``udpin:[::1]:14540``.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Endpoint", "parse_url"]


@dataclass(frozen=True)
class Endpoint:
    mode: str   # "udpout" or "udpin"
    host: str
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.mode}:{host}:{self.port}"


def parse_url(url: object) -> Endpoint:
    """Parse ``udpout:HOST:PORT`` / ``udpin:HOST:PORT``; ValueError with a one-line message
    (also for a value that is not a string: a configuration may hold anything)."""
    if not isinstance(url, str):
        raise ValueError(f"expected udpin:HOST:PORT or udpout:HOST:PORT, got {url!r}")
    scheme, sep, rest = url.partition(":")
    if not sep:
        raise ValueError(f"{url!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    scheme = scheme.lower()
    if scheme == "udp":
        scheme = "udpin"
    if scheme not in ("udpout", "udpin"):
        raise ValueError(f"{url!r}: scheme must be udpin or udpout (got {scheme!r})")
    host, sep, port_txt = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or not host:
        raise ValueError(f"{url!r}: expected {scheme}:HOST:PORT")
    try:
        port = int(port_txt)
    except ValueError:
        raise ValueError(f"{url!r}: port {port_txt!r} is not a number") from None
    if not (0 < port < 65536) and not (scheme == "udpin" and port == 0):
        raise ValueError(f"{url!r}: port {port} is out of range 1..65535")
    return Endpoint(scheme, host, port)
