"""Free ports and Zenoh endpoints on 127.0.0.1 (for `swarm up`, the tests and benchmarks)."""

from __future__ import annotations

import random
import socket
from pathlib import Path


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 that was free a moment ago (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def zenoh_endpoint() -> str:
    """A fresh TCP endpoint for a Zenoh peer to listen on."""
    return f"tcp/127.0.0.1:{free_port()}"


#: Where the OS picks the local ports of outgoing connections, when it does not say.
EPHEMERAL = (32768, 60999)
#: Lowest port of a block (below: registered services' well-known ports).
BLOCK_FLOOR = 10000


def ephemeral_ports(path: Path = Path("/proc/sys/net/ipv4/ip_local_port_range")) -> tuple[int, int]:
    """The range (low, high) the OS picks outgoing connections' local ports from."""
    try:
        low, high = (int(x) for x in path.read_text().split())
    except (OSError, ValueError):
        return EPHEMERAL
    return low, high


def free_port_block(count: int, stride: int, kind: int = socket.SOCK_STREAM) -> int:
    """A base port P with P + stride·i free for every i < count (checked by binding them),
    outside the ephemeral range where it fits: a port there that is free now can be taken
    by any outgoing connection (the run's own Zenoh and MAVLink clients) before its server
    binds it, which a block of a hundred vehicles' ports, 1000 wide, met in practice."""
    span = stride * (count - 1) + 1
    low, high = ephemeral_ports()
    below = range(BLOCK_FLOOR, low - span + 1)
    above = range(high + 1, 65536 - span + 1)
    pick = random.SystemRandom()
    for _ in range(50):
        if below or above:
            base = pick.choice(below if len(below) >= len(above) else above)
        else:
            base = free_port(kind)
            if base + span > 65536:
                continue
        sockets: list[socket.socket] = []
        try:
            for i in range(count):
                sock = socket.socket(socket.AF_INET, kind)
                sockets.append(sock)
                sock.bind(("127.0.0.1", base + stride * i))
            return base
        except OSError:
            continue
        finally:
            for sock in sockets:
                sock.close()
    raise RuntimeError("no free block of ports on 127.0.0.1")
