"""The test network helpers: namespaces wired by a veth pair or a lossy wire carry TCP,
a cut link carries nothing, and everything is gone afterwards."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.netns import Host, Network, unavailable

pytestmark = pytest.mark.timeout(60)
#: A one-shot TCP exchange: a server in one namespace answers one line to a client in the
#: other (run with `python -c`; argv: role, address, port).
EXCHANGE = """
import socket, sys
role, host, port = sys.argv[1], sys.argv[2], int(sys.argv[3])
if role == "server":
    with socket.create_server((host, port)) as srv:
        print("listening", flush=True)
        conn, _ = srv.accept()
        with conn:
            conn.sendall(conn.recv(100) * 100)
else:
    with socket.create_connection((host, port), timeout=float(sys.argv[4])) as c:
        c.sendall(b"x" * 100)
        got = b""
        while len(got) < 10000:
            chunk = c.recv(65536)
            if not chunk:
                break
            got += chunk
        print(len(got))
"""


def _exchange(server: Host, client: Host, address: str, timeout: float = 10.0) -> str:
    srv = subprocess.Popen(
        server.exec([sys.executable, "-c", EXCHANGE, "server", address, "7000"]),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert srv.stdout is not None and srv.stdout.readline().strip() == "listening"
        done = subprocess.run(
            client.exec([sys.executable, "-c", EXCHANGE, "client", address, "7000", str(timeout)]),
            capture_output=True,
            text=True,
            check=False,
            timeout=30,
        )
        return done.stdout.strip() if done.returncode == 0 else "failed"
    finally:
        srv.kill()
        srv.wait(timeout=5)


def _namespaces() -> list[str]:
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=True)
    return [line.split()[0] for line in listing.stdout.splitlines() if line.strip()]


@pytest.mark.parametrize("kind", ["veth", "lossy wire"])
def test_links_carry_tcp_until_cut(kind: str) -> None:
    reason = unavailable("tun" if kind == "lossy wire" else "netns")
    if reason:
        pytest.skip(reason)
    with Network() as net:
        a, b = net.host("a"), net.host("b")
        if kind == "veth":
            link = net.link(a, b)
        else:
            link = net.lossy_link(a, b, loss=0.2, delay=0.01, sender=a)
        assert _exchange(b, a, link.ip(b)) == "10000"
        if kind == "lossy wire":
            wire = net.wires[0]
            assert wire.dropped > 0 and wire.passed > wire.dropped
        link.cut(a)
        assert _exchange(b, a, link.ip(b), timeout=2.0) == "failed"
        names = {a.ns, b.ns}
    assert not names & set(_namespaces())
