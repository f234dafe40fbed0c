"""Free ports and Zenoh endpoints on 127.0.0.1 (for `swarm up`, the tests and benchmarks)."""

from __future__ import annotations

import socket


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 that was free a moment ago (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def zenoh_endpoint() -> str:
    """A fresh TCP endpoint for a Zenoh peer to listen on."""
    return f"tcp/127.0.0.1:{free_port()}"


def free_port_block(count: int, stride: int, kind: int = socket.SOCK_STREAM) -> int:
    """A base port P with P + stride·i free for every i < count (checked by binding them)."""
    for _ in range(50):
        base = free_port(kind)
        if base + stride * count >= 65536:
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
