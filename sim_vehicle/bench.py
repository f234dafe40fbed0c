"""Emulator capacity: cost of one 50 Hz fleet tick with default telemetry and 20 Hz setpoints.

In-process and socket-free (links that only count bytes), so it measures the emulator itself:
physics, protocol handling of every vehicle's setpoint stream, telemetry building and packing.
Socket system calls come on top. `make bench` runs `main()`.
"""

from __future__ import annotations

import os
import platform
import time
import tracemalloc
from dataclasses import dataclass

from sim_vehicle.codec import MAV, Message, Parser
from sim_vehicle.emulator import Emulator, EmulatorConfig
from sim_vehicle.transport import Endpoint, Link

VELOCITY_MASK = 0b110111000111  # SET_POSITION_TARGET_LOCAL_NED, velocity only
SETPOINT_RATE = 20.0  # Hz, per vehicle


class _CountingLink(Link):
    def __init__(self) -> None:
        self.bytes = 0

    def send(self, data: bytes) -> None:
        self.bytes += len(data)


@dataclass(frozen=True)
class Capacity:
    """n vehicles: mean wall time of one tick (ms), real-time factor (simulated s per wall
    s; >= 1 keeps up), telemetry bytes per vehicle per simulated s, memory per vehicle (KiB)."""

    n: int
    tick_ms: float
    realtime_factor: float
    tx_bytes_per_vehicle_s: float
    kib_per_vehicle: float


def measure(n: int, flavour: str = "px4", seconds: float = 4.0) -> Capacity:
    """Run n vehicles for `seconds` of simulated time as fast as possible."""
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    em = Emulator(EmulatorConfig(count=n, flavour=flavour, base_port=0, record=False))
    links = []
    for v in em.vehicles:
        ep = Endpoint(lambda _link, _msgs: None, v.counters, None)
        link = _CountingLink()
        ep.links = [link]
        links.append(link)
        em.endpoints.append(ep)
    if flavour == "ardupilot":  # ArduPilot streams nothing until asked: ask like a GCS
        for v in em.vehicles:
            for stream, rate in ((2, 1.0), (6, 10.0), (10, 10.0), (12, 1.0)):
                v._data_stream(stream, rate, 1)
    memory = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    gcs = type(MAV)(None, 255, 190)
    frames = [
        gcs.set_position_target_local_ned_encode(
            0, v.sysid, 1, 1, VELOCITY_MASK, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0
        ).pack(gcs)
        for v in em.vehicles
    ]
    parsers = [Parser(v.counters) for v in em.vehicles]
    sinks = [em._sink(i) for i in range(n)]
    every = max(1, round(1.0 / (SETPOINT_RATE * em.fleet.dt)))
    reply = _CountingLink()
    ticks = round(seconds / em.fleet.dt)
    start = time.perf_counter()
    for k in range(ticks):
        em.tick()
        if k % every == 0:
            for i in range(n):
                msgs: list[Message] = parsers[i].parse(frames[i])
                sinks[i](reply, msgs)
    wall = time.perf_counter() - start
    sim = ticks * em.fleet.dt
    return Capacity(
        n,
        wall / ticks * 1e3,
        sim / wall,
        sum(link.bytes for link in links) / n / sim,
        memory / n / 1024,
    )


def capacity(sizes: tuple[int, ...] = (100, 250, 500, 1000)) -> list[Capacity]:
    return [measure(n) for n in sizes]


def main() -> None:
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; one core, 50 Hz physics, 20 Hz setpoints"
    )
    header = ("vehicles", "tick ms", "x real time", "B/s/vehicle", "KiB/vehicle")
    print(f"{header[0]:>8} {header[1]:>8} {header[2]:>11} {header[3]:>12} {header[4]:>12}")
    for row in capacity():
        print(
            f"{row.n:>8} {row.tick_ms:8.2f} {row.realtime_factor:11.2f} "
            f"{row.tx_bytes_per_vehicle_s:12.0f} {row.kib_per_vehicle:12.1f}"
        )
    print("real time needs x real time >= 1 (a 20 ms tick budget)")


if __name__ == "__main__":
    main()
