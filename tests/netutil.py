"""Loopback helpers for tests: free ports and Zenoh endpoints on 127.0.0.1."""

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
