"""Network namespaces as hosts for tests: create them, wire them with veth pairs, impair a
link with `tc netem` (or use a lossy user-space wire where the kernel has no netem), cut a
link, and always remove everything (processes left in a namespace are killed by pid first).

    with Network() as net:
        a, b = net.host("gcs"), net.host("router")
        link = net.link(a, b)                 # link.ip(a), link.ip(b): 10.77.k.1 / .2
        subprocess.Popen(a.exec(["python", ...]))
        link.cut(a)                           # `ip link set ... down` on a's end

`unavailable(need)` gives the reason a machine cannot do this (not root, no `ip`, no netem
qdisc, no TUN device), for `pytest.skip`.
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
import signal
import subprocess
import threading
from dataclasses import dataclass
from types import TracebackType
from typing import Self

from tests.lossy_wire import LossyWire, tun_in_namespace

#: Namespace names start with this and the creating process id (stale ones are found by it).
PREFIX = "swt"
#: Links get 10.77.<k>.0/24: end a is .1, end b is .2.
SUBNET = "10.77"


def _run(*argv: str) -> str:
    done = subprocess.run(argv, capture_output=True, text=True, check=False, timeout=30)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: {done.stderr.strip() or done.returncode}")
    return done.stdout


@functools.cache
def unavailable(need: str = "netns") -> str | None:
    """Why network namespaces (need "netns"), with the netem qdisc ("netem") or with TUN
    devices ("tun"), cannot be used here; None when they can."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    for tool in ("ip", *(("tc",) if need == "netem" else ())):
        if shutil.which(tool) is None:
            return f"no `{tool}` command (iproute2)"
    what = "network namespaces"
    try:
        with Network() as net:
            probe = net.host(f"probe{threading.get_native_id()}")  # threads probe at once
            what = {"netem": "the netem qdisc", "tun": "TUN devices"}.get(need, what)
            if need == "netem":
                _run("tc", "-n", probe.ns, "qdisc", "add", "dev", "lo", "root", "netem")
            elif need == "tun":
                os.close(tun_in_namespace(probe.ns, "probe"))
    except RuntimeError as exc:
        return f"cannot use {what}: {exc}"
    return None


@dataclass(frozen=True)
class Host:
    """One namespace, standing for one machine."""

    name: str
    ns: str

    def exec(self, argv: list[str]) -> list[str]:
        """argv run inside this host (the child keeps the pid: `ip netns exec` execs)."""
        return ["ip", "netns", "exec", self.ns, *argv]

    def pids(self) -> list[int]:
        return [int(p) for p in _run("ip", "netns", "pids", self.ns).split()]


@dataclass(frozen=True)
class Link:
    """A veth pair between hosts a and b, addresses 10.77.k.1 (a) and 10.77.k.2 (b), /24."""

    a: Host
    b: Host
    k: int

    def ip(self, host: Host) -> str:
        return f"{SUBNET}.{self.k}.{1 if host == self.a else 2}"

    def dev(self, host: Host) -> str:
        """host's end: named after the other host."""
        return f"to-{(self.b if host == self.a else self.a).name}"[:15]

    def netem(self, loss: float, delay: float, sender: Host | None = None) -> None:
        """Drop `loss` (0..1) of the packets `sender` sends on the link (None: both ends'),
        delay the rest `delay` s."""
        for host in (self.a, self.b) if sender is None else (sender,):
            _run(
                "tc", "-n", host.ns, "qdisc", "add", "dev", self.dev(host), "root",
                "netem", "delay", f"{delay * 1000:g}ms", "loss", f"{loss * 100:g}%",
            )  # fmt: skip

    def cut(self, host: Host) -> None:
        """Take host's end of the link down (the cable pulled)."""
        _run("ip", "-n", host.ns, "link", "set", self.dev(host), "down")


class Network:
    """Hosts and links, all removed on exit (their processes killed first)."""

    def __init__(self) -> None:
        self.hosts: list[Host] = []
        self.links: list[Link] = []
        self.wires: list[LossyWire] = []
        _remove_stale()

    def host(self, name: str) -> Host:
        host = Host(name, f"{PREFIX}{os.getpid()}-{name}")
        _run("ip", "netns", "add", host.ns)
        self.hosts.append(host)
        _run("ip", "-n", host.ns, "link", "set", "lo", "up")
        return host

    def link(self, a: Host, b: Host) -> Link:
        link = Link(a, b, len(self.links) + 1)
        _run(
            "ip", "link", "add", link.dev(a), "netns", a.ns, "type", "veth",
            "peer", "name", link.dev(b), "netns", b.ns,
        )  # fmt: skip
        return self._address(link)

    def lossy_link(
        self, a: Host, b: Host, loss: float, delay: float, sender: Host | None = None
    ) -> Link:
        """A link through a `LossyWire` (TUN devices): `loss` (0..1) of the packets that
        `sender` sends (None: both ends) dropped, the others delayed `delay` s."""
        link = Link(a, b, len(self.links) + 1)
        fd_a = tun_in_namespace(a.ns, link.dev(a))
        try:
            fd_b = tun_in_namespace(b.ns, link.dev(b))
        except RuntimeError:
            os.close(fd_a)
            raise
        if sender == b:
            fd_a, fd_b = fd_b, fd_a
        self.wires.append(LossyWire(fd_a, fd_b, loss, delay, sender is None, seed=link.k))
        return self._address(link)

    def _address(self, link: Link) -> Link:
        self.links.append(link)
        for host in (link.a, link.b):
            dev = link.dev(host)
            _run("ip", "-n", host.ns, "addr", "add", f"{link.ip(host)}/24", "dev", dev)
            _run("ip", "-n", host.ns, "link", "set", dev, "up")
        return link

    def close(self) -> None:
        for wire in self.wires:
            wire.close()
        self.wires.clear()
        for host in reversed(self.hosts):
            _remove(host.ns)
        self.hosts.clear()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _remove(ns: str) -> None:
    """Kill what still runs in ns, then delete it (its veth ends go with it)."""
    for pid in Host("", ns).pids():
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False, timeout=30)


def _remove_stale() -> None:
    """Namespaces of test processes that died without cleaning up."""
    listing = subprocess.run(
        ["ip", "netns", "list"], capture_output=True, text=True, check=False, timeout=30
    )
    for line in listing.stdout.splitlines():
        ns = line.split()[0] if line.split() else ""
        owner = ns.removeprefix(PREFIX).partition("-")[0]
        if ns.startswith(PREFIX) and owner.isdigit() and not _alive(int(owner)):
            _remove(ns)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
