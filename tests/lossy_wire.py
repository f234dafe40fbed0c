"""A lossy point-to-point wire between two network namespaces, in user space: the stand-in
for `tc netem` where the kernel has no netem qdisc.

Each end is a TUN device (IP packets, no link layer) created inside its namespace; one
thread moves packets between the two, dropping each with probability `loss` and delivering
the others `delay` seconds later, in each direction or in one. The kernels on both sides
see real packet loss: TCP retransmits, as on a bad radio link.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import heapq
import itertools
import os
import random
import selectors
import struct
import threading
import time

CLONE_NEWNET = 0x40000000
TUNSETIFF = 0x400454CA
IFF_TUN, IFF_NO_PI = 0x0001, 0x1000
#: Largest packet moved (bytes): above any MTU used here.
MAX_PACKET = 65535


def tun_in_namespace(ns: str, name: str) -> int:
    """Open a new TUN device `name` inside namespace `ns` (its fd; closing it removes it).
    A short-lived thread enters the namespace, so the caller's own namespace is untouched."""
    result: dict[str, int | OSError] = {}

    def create() -> None:
        libc = ctypes.CDLL(None, use_errno=True)
        try:
            ns_fd = os.open(f"/run/netns/{ns}", os.O_RDONLY)
            try:
                if libc.setns(ns_fd, CLONE_NEWNET) != 0:
                    raise OSError(ctypes.get_errno(), f"setns {ns}")
            finally:
                os.close(ns_fd)
            fd = os.open("/dev/net/tun", os.O_RDWR)
            fcntl.ioctl(fd, TUNSETIFF, struct.pack("16sH", name.encode(), IFF_TUN | IFF_NO_PI))
            result["fd"] = fd
        except OSError as exc:
            result["error"] = exc

    thread = threading.Thread(target=create)
    thread.start()
    thread.join()
    fd = result.get("fd")
    if not isinstance(fd, int):
        raise RuntimeError(f"cannot create a TUN device in {ns}: {result.get('error')}")
    return fd


class LossyWire:
    """Moves packets between TUN fds a and b: `loss` in 0..1 per packet, `delay` in s, on
    the packets a sends and, if `both_ways`, on those b sends (the others pass at once)."""

    def __init__(
        self, a: int, b: int, loss: float, delay: float, both_ways: bool = True, seed: int = 0
    ) -> None:
        self.fds, self.loss, self.delay = (a, b), loss, delay
        self.passed = self.dropped = 0
        self._rng = random.Random(seed)
        self._selector = selectors.DefaultSelector()
        for fd, other, impaired in ((a, b, True), (b, a, both_ways)):
            os.set_blocking(fd, False)
            self._selector.register(fd, selectors.EVENT_READ, (other, impaired))
        self._due: list[tuple[float, int, int, bytes]] = []  # (due time, order, fd, packet)
        self._order = itertools.count()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            while self._due and self._due[0][0] <= now:
                _, _, fd, packet = heapq.heappop(self._due)
                with contextlib.suppress(OSError):  # the far end is down: lost, as on a wire
                    os.write(fd, packet)
            timeout = min(self._due[0][0] - now, 0.1) if self._due else 0.1
            for key, _ in self._selector.select(max(timeout, 0.0)):
                with contextlib.suppress(OSError):  # nothing to read, or the device is down
                    packet = os.read(key.fd, MAX_PACKET)
                    other, impaired = key.data
                    if not impaired:
                        os.write(other, packet)
                    elif self._rng.random() < self.loss:
                        self.dropped += 1
                    else:
                        self.passed += 1
                        due = now + self.delay
                        heapq.heappush(self._due, (due, next(self._order), other, packet))

    def close(self) -> None:
        """Stop moving packets and close both ends (the TUN devices go with them)."""
        self._stop.set()
        self._thread.join(timeout=10)
        self._selector.close()
        for fd in self.fds:
            os.close(fd)
