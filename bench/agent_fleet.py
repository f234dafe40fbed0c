"""Setpoint rate of `swarm agent --all` with many agents in one process (issue #4).

Run: `.venv/bin/python -m bench.agent_fleet [--count 50] [--rate HZ] [--window S]`.

`swarm emulate --count N` (ArduPilot layout, one TCP server per vehicle) and `swarm agent
--all` (every agent in one process, each with its own MAVLink link) run as separate
processes on a N-vehicle scenario this benchmark writes to a temporary folder (paper-1 with
the vehicles on a 5 m grid). The agents' process is pinned to CPU 0 and the emulator to
CPU 1 (when there is one), so the agents have exactly one core. This process plays the
ground station: one Zenoh peer session connected to the agents' endpoint, publishing the
formation command at 10 Hz. Once every agent reports `flying` it measures over WINDOW s:
the SET_POSITION_TARGET_LOCAL_NED setpoints each agent wrote to its link (read back from
its tlog, which records every frame as it is sent), and its state publications on the bus
(one per control step). The loop steps on deadlines at the configured rate and also once
per formation command, so a 20 Hz loop with 10 Hz commands makes up to 30 steps per
second. Prints the machine, the cores, min / median / mean rates against the configured
one, and the CPU use (% of one core, all threads, from /proc) of both processes.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from bench.common import Children, CpuWindow, machine_line
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    BusDecodeError,
    FormationCommand,
    VehicleState,
    bus_clock,
    decode,
)
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.loopback import free_port_block, zenoh_endpoint
from vehicle_link.mission.derive import derive_scenario

MISSION = "agent-fleet"
COMMAND_HZ = 10.0
FLYING_TIMEOUT = 180.0  # s for every agent to connect, arm, take off
CENTRE = (0.0, 0.0, 15.0)  # m, ENU
R_A = 7.0  # m: room on the sphere for 50 drones (about 3 m apart)


def write_scenario(folder: Path, count: int, rate: float) -> Path:
    """paper-1 with `count` vehicles on a 5 m grid, the given setpoint rate, renamed."""

    def edit(data: dict[str, Any]) -> None:
        data["formation"]["setpoint_rate"] = rate
        data["vehicles"] = [
            {"position": [5.0 * (i % 10) - 22.5, 5.0 * (i // 10) - 10.0, 10.0]}
            for i in range(count)
        ]

    return derive_scenario(folder, MISSION, edit)[0]


async def _publish(bus: Bus, members: tuple[int, ...]) -> None:
    seq = 0
    while True:
        seq += 1
        bus.publish(
            keys.formation_command(MISSION),
            FormationCommand(
                t=bus_clock(),
                seq=seq,
                centre=CENTRE,
                v_c=(0.0, 0.0, 0.0),
                a_c=(0.0, 0.0, 0.0),
                members=members,
                r_a=R_A,
                k_s=0.1,  # radial stiffness 2 k_s r_a^2 ≈ 10 1/s
                k_r=5.0,
                saturation=3.0,
            ),
        )
        await asyncio.sleep(1.0 / COMMAND_HZ)


async def measure(
    endpoint: str, count: int, window: float, kids: Children, pids: list[int]
) -> tuple[dict[int, float], dict[int, float], tuple[float, float]]:
    """Per-agent state publications per second over the window, the CPU % of each pid, and
    the window (Unix s, the tlogs' clock)."""
    flying: set[int] = set()
    counts: Counter[int] = Counter()
    measuring = False

    def on_state(key: str, payload: bytes) -> None:
        vid = keys.vehicle_id_of(key)
        if measuring and vid is not None:
            counts[vid] += 1  # counted, not decoded: the measurement stays light
        elif len(flying) < count:
            with contextlib.suppress(BusDecodeError):
                state = decode(payload, VehicleState)
                if state.status == "flying":
                    flying.add(state.id)

    async with Bus(BusConfig(connect=(endpoint,))) as bus:
        bus.subscribe_raw(keys.vehicle(MISSION, "*", "state"), on_state)
        publisher = asyncio.create_task(_publish(bus, tuple(range(1, count + 1))))
        try:
            deadline = time.monotonic() + FLYING_TIMEOUT
            while len(flying) < count:
                kids.check()
                if time.monotonic() > deadline:
                    raise TimeoutError(f"only {len(flying)} of {count} agents flying")
                await asyncio.sleep(0.5)  # polling the children, not synchronising
            cpu = CpuWindow(pids)
            cpu.start()
            start, measuring, opened = time.monotonic(), True, time.time()
            await asyncio.sleep(window)
            measuring, elapsed, closed = False, time.monotonic() - start, time.time()
            load = cpu.percent()
        finally:
            publisher.cancel()
    return {vid: counts[vid] / elapsed for vid in range(1, count + 1)}, load, (opened, closed)


def setpoint_rate(tlog: Path, window: tuple[float, float]) -> float:
    """Setpoints per second an agent wrote to its link within the window (Unix s)."""
    log = mavutil.mavlink_connection(str(tlog))
    sent = 0
    while (msg := log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        sent += window[0] <= msg._timestamp <= window[1]
    log.close()
    return sent / (window[1] - window[0])


def _cores() -> tuple[set[int] | None, set[int] | None]:
    """CPU sets for the agents and the emulator: one core each when there are two."""
    available = sorted(os.sched_getaffinity(0))
    if len(available) < 2:
        return None, None
    return {available[0]}, {available[1]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=50)
    parser.add_argument("--rate", type=float, default=20.0, help="control loop rate, Hz")
    parser.add_argument("--window", type=float, default=20.0, help="measurement, s")
    args = parser.parse_args()
    print(machine_line())
    agent_cores, emulator_cores = _cores()
    with tempfile.TemporaryDirectory(prefix="agent-fleet-") as folder:
        tlogs = Path(folder) / "tlogs"
        with Children() as kids:
            scenario = str(write_scenario(Path(folder), args.count, args.rate))
            base = free_port_block(args.count, 10)
            endpoint = zenoh_endpoint()
            common = ("--scenario", scenario, "--base-port", str(base))
            emulator = kids.start(
                "emulator", "gcs.cli", "emulate", "--count", str(args.count), *common,
                cores=emulator_cores,
            )  # fmt: skip
            if not emulator.wait_log("emulating", 60.0):
                raise RuntimeError(f"the emulator did not start:\n{emulator.tail()}")
            agents = kids.start(
                "agents", "gcs.cli", "agent", "--all", *common, "--zenoh-listen", endpoint,
                "--tlog-dir", str(tlogs), cores=agent_cores,
            )  # fmt: skip
            pinned = sorted(os.sched_getaffinity(agents.proc.pid))
            pids = [agents.proc.pid, emulator.proc.pid]
            steps, load, window = asyncio.run(
                measure(endpoint, args.count, args.window, kids, pids)
            )
        sent = [setpoint_rate(tlogs / f"vehicle-{vid}.tlog", window) for vid in sorted(steps)]
    print(
        f"{args.count} agents in one process on CPU {','.join(map(str, pinned))}, configured "
        f"{args.rate:g} Hz, formation commands at {COMMAND_HZ:g} Hz, {args.window:g} s after "
        "all were flying"
    )
    print(f"{'per agent, Hz':>28} {'min':>6} {'median':>6} {'mean':>6}")
    for name, values in (("setpoints sent (tlogs)", sent), ("states published", steps.values())):
        hz = np.array(list(values))
        print(f"{name:>28} {hz.min():6.1f} {np.median(hz):6.1f} {hz.mean():6.1f}")
    print(f"agent process CPU {load[agents.proc.pid]:.0f} % of one core, "
          f"emulator {load[emulator.proc.pid]:.0f} %")  # fmt: skip


if __name__ == "__main__":
    main()
