"""Where the web console listens, `[HOST:]PORT` as given to `--web`, and the key of its
address that lets a page command (`gcs.web.control`): no web library here, so that parsing
the options costs nothing."""

from __future__ import annotations

import ipaddress
import os
import re
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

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


#: The request header that carries the console's key.
KEY_HEADER: Final = "X-Swarm-Key"
#: The environment variable a parent (`swarm up`) hands the console's key down in.
WEB_KEY_ENV: Final = "SWARM_WEB_KEY"
#: Bytes of randomness in a made key.
KEY_BYTES = 24
MIN_KEY_CHARS = 16
_KEY_CHARS = re.compile(r"[A-Za-z0-9_-]+")


def console_key(environ: Mapping[str, str] = os.environ) -> str:
    """The key handed down in WEB_KEY_ENV, else a new random one. ValueError (naming the
    variable) for a handed-down key shorter than MIN_KEY_CHARS or not URL-safe."""
    key = environ.get(WEB_KEY_ENV)
    if key is None:
        return secrets.token_urlsafe(KEY_BYTES)
    if len(key) < MIN_KEY_CHARS or _KEY_CHARS.fullmatch(key) is None:
        raise ValueError(f"{WEB_KEY_ENV}: at least {MIN_KEY_CHARS} characters of A-Z a-z 0-9 - _")
    return key
