"""Ground-station load: `swarm gcs --headless` fed by N vehicles over real Zenoh (issue #5).

Run: `.venv/bin/python -m bench.gcs_load [N ...]` (default 5 20 50; about 20 s each).

`swarm gcs --mission paper-1 --headless` runs as its own process and listens on a loopback
TCP endpoint; this process is the driver: one Zenoh peer session (explicit endpoint,
multicast scouting off) connected to it, holding N liveliness presence tokens and
publishing, for every vehicle, its VehicleState at 20 Hz and a camera observation of the
target at 10 Hz (h_acc 0.5 m, velocity with vel_acc 0.2 m/s), each vehicle at its own phase.
It subscribes to the formation command. After every vehicle is a member of the command,
over a WINDOW s window it measures the ground station's CPU use (all its threads, from
/proc/PID/stat, % of one core), the formation commands it published per second, the age
of those commands on arrival at the driver (bus clock; p50 and p99: a growing age means the
station falls behind) and its resident memory at the end; the driver's own CPU and the
messages it offered per second are printed alongside (both share the machine's cores).
"""

from __future__ import annotations

import asyncio
import os
import sys
import time

import numpy as np

from bench.common import Children, CpuWindow, machine_line, rss_kib
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand, Observation, VehicleState, bus_clock
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.loopback import zenoh_endpoint
from vehicle_link.mission.loader import load_scenario

SIZES = (5, 20, 50)
WINDOW = 15.0  # s
SETTLE = 2.0  # s after every vehicle became a member
JOIN_TIMEOUT = 30.0  # s
STATE_HZ, OBS_HZ = 20.0, 10.0
SCENARIO = load_scenario("paper-1")


class Driver:
    """N simulated vehicles on one bus session: states, observations, presence."""

    def __init__(self, bus: Bus, n: int, rng: np.random.Generator) -> None:
        self.bus, self.n, self.rng = bus, n, rng
        mission = SCENARIO.name
        self.state_keys = [keys.vehicle(mission, i + 1, "state") for i in range(n)]
        self.obs_keys = [keys.vehicle(mission, i + 1, "observation") for i in range(n)]
        u = rng.normal(size=(n, 3))
        self.positions = (
            np.array([*SCENARIO.targets[0].position, SCENARIO.guidance.altitude])
            + u / np.linalg.norm(u, axis=1, keepdims=True) * SCENARIO.laws.r_a
        )
        self.published = 0
        self.commands: list[FormationCommand] = []
        self.command_age: list[float] = []  # s from the command's t to its arrival here
        self.seq = 0

    def on_command(self, _key: str, command: FormationCommand) -> None:
        self.commands.append(command)
        self.command_age.append(bus_clock() - command.t)

    def _state(self, i: int) -> None:
        self.seq += 1
        p = self.positions[i]
        self.bus.publish(
            self.state_keys[i],
            VehicleState(
                id=i + 1, t=bus_clock(), seq=self.seq, p=(float(p[0]), float(p[1]), float(p[2])),
                v=(0.0, 0.0, 0.0), autopilot="ardupilot", mode="GUIDED", armed=True,
                status="flying", battery=0.9,
            ),
        )  # fmt: skip
        self.published += 1

    def _observation(self, i: int) -> None:
        self.seq += 1
        x, y = np.asarray(SCENARIO.targets[0].position) + self.rng.normal(0.0, 0.5, 2)
        self.bus.publish(
            self.obs_keys[i],
            Observation(
                observer=i + 1, t=bus_clock(), seq=self.seq, p=(float(x), float(y)), h_acc=0.5,
                v=(0.0, 0.0), vel_acc=0.2, dist=10.0,
            ),
        )  # fmt: skip
        self.published += 1

    async def run(self, stop: asyncio.Event) -> None:
        """Publish every vehicle's streams at their rates, staggered by vehicle, until stop."""
        start = time.monotonic()
        phase = np.arange(self.n) / self.n
        next_state = start + phase / STATE_HZ
        next_obs = start + phase / OBS_HZ
        while not stop.is_set():
            now = time.monotonic()
            for i in np.flatnonzero(next_state <= now):
                self._state(int(i))
                next_state[i] += 1.0 / STATE_HZ
            for i in np.flatnonzero(next_obs <= now):
                self._observation(int(i))
                next_obs[i] += 1.0 / OBS_HZ
            wake = min(float(next_state.min()), float(next_obs.min()))
            await asyncio.sleep(max(wake - time.monotonic(), 0.0))


async def _measure(endpoint: str, n: int, gcs_pid: int, kids: Children) -> tuple[float, ...]:
    async with Bus(BusConfig(connect=(endpoint,))) as bus:
        driver = Driver(bus, n, np.random.default_rng(n))
        for i in range(n):
            bus.declare_presence(keys.vehicle_presence(SCENARIO.name, i + 1))
        bus.subscribe(keys.formation_command(SCENARIO.name), FormationCommand, driver.on_command)
        stop = asyncio.Event()
        task = asyncio.create_task(driver.run(stop))
        try:
            deadline = time.monotonic() + JOIN_TIMEOUT
            while not (driver.commands and len(driver.commands[-1].members) == n):
                kids.check()
                if time.monotonic() > deadline:
                    raise TimeoutError(f"the ground station never listed all {n} vehicles")
                await asyncio.sleep(0.1)  # polling the command list, not synchronising
            await asyncio.sleep(SETTLE)
            cpu = CpuWindow([gcs_pid, os.getpid()])
            cpu.start()
            commands0, published0, t0 = len(driver.commands), driver.published, time.monotonic()
            await asyncio.sleep(WINDOW)
            percent = cpu.percent()
            wall = time.monotonic() - t0
            window = driver.commands[commands0:]
            members = min(len(c.members) for c in window) if window else 0
            kids.check()
            return (
                percent[gcs_pid],
                len(window) / wall,
                members,
                rss_kib(gcs_pid) / 1024.0,
                percent[os.getpid()],
                (driver.published - published0) / wall,
                *np.percentile(driver.command_age[commands0:], (50, 99)) * 1e3,
            )
        finally:
            stop.set()
            await task


def measure(n: int) -> tuple[float, ...]:
    """(gcs CPU %, commands/s, min members, gcs MiB resident, driver CPU %, offered msg/s,
    command age at the driver p50 and p99 in ms)."""
    endpoint = zenoh_endpoint()
    with Children() as kids:
        gcs = kids.start(
            "gcs", "gcs.cli", "gcs", "--mission", SCENARIO.name, "--headless",
            "--zenoh-listen", endpoint,
        )  # fmt: skip
        return asyncio.run(_measure(endpoint, n, gcs.proc.pid, kids))


def main() -> None:
    sizes = [int(a) for a in sys.argv[1:]] or list(SIZES)
    print(f"machine: {machine_line()}")
    print(
        f"swarm gcs --headless in its own process; driver: N vehicles, states {STATE_HZ:g} Hz, "
        f"observations {OBS_HZ:g} Hz each, presence tokens; {WINDOW:g} s window"
    )
    print(
        f"{'vehicles':>8} {'gcs CPU %':>9} {'commands/s':>10} {'members':>7} {'gcs MiB':>8} "
        f"{'driver CPU %':>12} {'offered msg/s':>13} {'cmd age p50/p99 ms':>18}"
    )
    for n in sizes:
        cpu, rate, members, mib, driver_cpu, offered, age50, age99 = measure(n)
        print(
            f"{n:>8} {cpu:9.1f} {rate:10.1f} {members:7.0f} {mib:8.1f} {driver_cpu:12.1f} "
            f"{offered:13.0f} {age50:10.2f} {age99:7.2f}"
        )
    print(
        "CPU % of one core; the ground station steps on every observation (event-driven) "
        "and at least at 10 Hz, so commands/s follows the observation rate; cmd age: from "
        "the command's time stamp to its arrival at the driver (a growing age = a backlog)"
    )


if __name__ == "__main__":
    main()
