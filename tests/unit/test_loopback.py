"""Free ports on 127.0.0.1: a block of vehicles' ports lies outside the range the OS gives
outgoing connections, where one of the run's own clients could take a port before its
server binds it."""

from __future__ import annotations

import socket
from pathlib import Path

from vehicle_link.loopback import EPHEMERAL, ephemeral_ports, free_port_block


def test_a_block_of_a_hundred_vehicles_ports_is_free_and_not_ephemeral() -> None:
    low, high = ephemeral_ports()
    for stride in (1, 10):
        base = free_port_block(100, stride)
        ports = [base + stride * i for i in range(100)]
        assert all(not low <= port <= high for port in ports), (base, low, high)
        sockets = [socket.socket(socket.AF_INET, socket.SOCK_STREAM) for _ in ports]
        try:
            for sock, port in zip(sockets, ports, strict=True):
                sock.bind(("127.0.0.1", port))  # every one of them still free
        finally:
            for sock in sockets:
                sock.close()


def test_the_ephemeral_range_is_read_or_defaulted(tmp_path: Path) -> None:
    given = tmp_path / "ip_local_port_range"
    given.write_text("40000\t50000\n")
    assert ephemeral_ports(given) == (40000, 50000)
    given.write_text("garbage\n")
    assert ephemeral_ports(given) == EPHEMERAL
    assert ephemeral_ports(tmp_path / "missing") == EPHEMERAL
