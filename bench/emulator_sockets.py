"""Emulator capacity over real sockets: `swarm emulate` as its own process, N vehicles in
the ArduPilot layout (one TCP server each), every vehicle asked for GLOBAL_POSITION_INT and
ATTITUDE at 10 Hz (plus its 1 Hz HEARTBEAT) and sent 20 Hz velocity setpoints by a driver
process. Prints the machine, and per N: the emulator's CPU use (% of one core), whether its
simulated clock kept up with the wall clock, and its resident memory per vehicle.

Run: `.venv/bin/python bench/emulator_sockets.py [N ...]` (default 100 250 500).
"""

from __future__ import annotations

import contextlib
import os
import platform
import selectors
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

WINDOW = 15.0  # s of measurement, after a warm-up
WARMUP = 5.0
SETPOINT_HZ = 20.0
VELOCITY_MASK = 0b110111000111


def _free_base(count: int) -> int:
    """A base port with base + 10 i free for i < count."""
    for base in range(20000, 60000 - 10 * count, 997):
        try:
            for i in range(count):
                with socket.socket() as s:
                    s.bind(("127.0.0.1", base + 10 * i))
            return base
        except OSError:
            continue
    raise RuntimeError("no free port range")


def _proc_cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _proc_rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def measure(n: int) -> tuple[float, float, float]:
    """(CPU % of one core, simulated seconds per wall second, KiB resident per vehicle)."""
    base = _free_base(n)
    emulator = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "emulate", "--count", str(n), "--base-port", str(base)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        assert emulator.stdout is not None
        for line in emulator.stdout:
            if line.startswith("emulating"):
                break
        mav = mavlink.MAVLink(None, 250, 191)
        selector = selectors.DefaultSelector()
        links = []
        for i in range(n):
            sock = socket.create_connection(("127.0.0.1", base + 10 * i))
            sock.setblocking(False)
            selector.register(sock, selectors.EVENT_READ, i)
            for msg_id in (33, 30):
                sock.sendall(
                    mav.command_long_encode(
                        i % 254 + 1, 1, 511, 0, msg_id, 1e5, 0, 0, 0, 0, 0
                    ).pack(mav)
                )
            links.append(sock)
        setpoints = [
            mav.set_position_target_local_ned_encode(
                0, i % 254 + 1, 1, 1, VELOCITY_MASK, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0).pack(mav)
            for i in range(n)
        ]  # fmt: skip
        parser = mavlink.MAVLink(None)
        boot_ms: list[tuple[float, int]] = []
        start = time.monotonic()
        cpu0 = wall0 = 0.0
        next_send = start
        while (now := time.monotonic()) < start + WARMUP + WINDOW:
            if now >= next_send:
                for sock, packet in zip(links, setpoints, strict=True):
                    with contextlib.suppress(BlockingIOError):
                        sock.send(packet)
                next_send += 1.0 / SETPOINT_HZ
            for key, _ in selector.select(timeout=max(0.0, next_send - time.monotonic())):
                data = key.fileobj.recv(65536)  # type: ignore[union-attr]
                if key.data == 0:  # vehicle 0's clock: time_boot_ms of its position
                    for msg in parser.parse_buffer(data) or []:
                        if msg.get_type() == "GLOBAL_POSITION_INT":
                            boot_ms.append((time.monotonic(), msg.time_boot_ms))
            if not cpu0 and now >= start + WARMUP:
                cpu0, wall0 = _proc_cpu_seconds(emulator.pid), now
        cpu = (_proc_cpu_seconds(emulator.pid) - cpu0) / (time.monotonic() - wall0)
        window = [(w, ms) for w, ms in boot_ms if w >= wall0]
        rate = (window[-1][1] - window[0][1]) / 1000.0 / (window[-1][0] - window[0][0])
        rss = _proc_rss_kib(emulator.pid) / n
        for sock in links:
            sock.close()
        return 100.0 * cpu, rate, rss
    finally:
        emulator.terminate()
        emulator.wait(timeout=20)


def main() -> None:
    sizes = [int(a) for a in sys.argv[1:]] or [100, 250, 500]
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; emulator and driver are separate processes"
    )
    print(f"{'vehicles':>8} {'CPU % core':>10} {'sim s/wall s':>12} {'KiB/vehicle':>12}")
    for n in sizes:
        cpu, rate, rss = measure(n)
        print(f"{n:>8} {cpu:10.1f} {rate:12.3f} {rss:12.1f}")
    print("real time: sim s/wall s stays at 1.000 and CPU stays below 100 %")


if __name__ == "__main__":
    main()
