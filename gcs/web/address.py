"""Where the web console listens: `[HOST:]PORT` as given to `--web` (no web library here,
so that parsing the option costs nothing)."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

DEFAULT_HOST = "127.0.0.1"


@dataclass(frozen=True)
class WebAddress:
    """host: an IP address or name to bind (default loopback only); port: 0..65535 (0: any
    free port, said in the log)."""

    host: str
    port: int

    @property
    def loopback(self) -> bool:
        """True when only this machine can reach it (127.0.0.0/8, ::1, localhost)."""
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False


def parse_web_address(text: str) -> WebAddress:
    """`PORT`, `HOST:PORT` or `[IPv6]:PORT`; ValueError("web: ...") naming the reason."""
    host, sep, port_text = text.strip().rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    elif host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not host or any(c.isspace() or c in "[]/" for c in host):
        raise ValueError(f"web: {text!r} is not [HOST:]PORT (the host is empty or malformed)")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"web: {text!r} is not [HOST:]PORT (the port is not a number)") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"web: a port is 0..65535, got {port}")
    return WebAddress(host, port)
