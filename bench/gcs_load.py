"""Ground-station load: `swarm gcs --headless` fed by N vehicles over real Zenoh (issue #5),
with the gathering of observations into one step off (`--gather 0`: one step per
observation, the default and the baseline) and on (`--gather 0.005`, the window it was
measured with), in the same run.

Run: `.venv/bin/python -m bench.gcs_load [--repeat K] [--staggered] [N ...]` (default
5 20 50, K = 1; about 20 s per N, mode and repeat; the modes alternate, medians of the K).

`swarm gcs --mission paper-1 --headless` runs as its own process and listens on a loopback
TCP endpoint; this process is the driver: one Zenoh peer session (explicit endpoint,
multicast scouting off) connected to it, holding N liveliness presence tokens and
publishing, for every vehicle, its VehicleState at 20 Hz (each vehicle at its own phase)
and a camera observation of the target at 10 Hz (h_acc 0.5 m, velocity with vel_acc
0.2 m/s): all N in the same instant, as the emulator's cameras report in one physics tick,
or with --staggered each vehicle at its own phase. It subscribes to the formation command
and the target estimate. After every vehicle is a member of the command, over a WINDOW s
window it measures the ground station's CPU use (all its threads, from /proc/PID/stat, %
of one core), the formation commands it published per second (what every agent decodes
and steps on), the age of those commands on arrival at the driver (bus clock; p50 and p99:
a growing age means the station falls behind), the time from publishing an observation to
the arrival of the first estimate that fused it (obs->cmd: the estimate and the command of
one step are published together; p50 and p99) and its resident memory at the end; the
driver's own CPU and the messages it offered per second are printed alongside (both share
the machine's cores).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import time
from dataclasses import astuple, dataclass

import numpy as np

from bench.common import Children, CpuWindow, machine_line, rss_kib
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    FormationCommand,
    Observation,
    TargetEstimate,
    VehicleState,
    bus_clock,
)
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.loopback import zenoh_endpoint
from vehicle_link.mission.loader import load_scenario

SIZES = (5, 20, 50)
WINDOW = 15.0  # s
SETTLE = 2.0  # s after every vehicle became a member
JOIN_TIMEOUT = 30.0  # s
STATE_HZ, OBS_HZ = 20.0, 10.0
SCENARIO = load_scenario("paper-1")
#: --gather of each mode: off, the default and the baseline (a step per observation); on, a
#: 5 ms window (gcs/gathering.py says why it is off by default).
MODES: dict[str, tuple[str, ...]] = {"off": ("--gather", "0"), "on": ("--gather", "0.005")}


@dataclass(frozen=True)
class Result:
    """One run's numbers (CPU % of one core; ages and latencies in ms)."""

    gcs_cpu: float
    commands: float  # per s
    members: float  # the fewest in a command of the window
    gcs_mib: float
    driver_cpu: float
    offered: float  # messages per s
    age50: float
    age99: float
    obs50: float  # obs->cmd
    obs99: float


class Driver:
    """N simulated vehicles on one bus session: states, observations, presence."""

    def __init__(self, bus: Bus, n: int, rng: np.random.Generator, together: bool) -> None:
        self.bus, self.n, self.rng, self.together = bus, n, rng, together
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
        self.observed: list[tuple[int, float]] = []  # (seq, bus time) of each observation
        self.fused: list[tuple[int, float]] = []  # (seq fused up to, arrival) of estimates
        self.seq = 0

    def on_command(self, _key: str, command: FormationCommand) -> None:
        self.commands.append(command)
        self.command_age.append(bus_clock() - command.t)

    def on_estimate(self, _key: str, estimate: TargetEstimate) -> None:
        if estimate.fused_up_to is not None:
            self.fused.append((estimate.fused_up_to[1], bus_clock()))

    def latencies(self, since: float) -> np.ndarray:
        """s from each observation published after `since` (bus time) to the arrival of
        the first estimate that fused it (one session: they arrive in the order sent)."""
        seqs, arrivals = np.array(self.fused, dtype=float).reshape(-1, 2).T
        order = np.maximum.accumulate(seqs)
        sent = np.array([o for o in self.observed if o[1] > since]).reshape(-1, 2)
        first = np.searchsorted(order, sent[:, 0])  # the first estimate fused up to it
        ok = first < len(order)
        return np.asarray(arrivals[first[ok]] - sent[ok, 1], dtype=float)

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
        t = bus_clock()
        self.bus.publish(
            self.obs_keys[i],
            Observation(
                observer=i + 1, t=t, seq=self.seq, p=(float(x), float(y)), h_acc=0.5,
                v=(0.0, 0.0), vel_acc=0.2, dist=10.0,
            ),
        )  # fmt: skip
        self.observed.append((self.seq, t))
        self.published += 1

    async def run(self, stop: asyncio.Event) -> None:
        """Publish every vehicle's streams at their rates, the states staggered by vehicle,
        the observations too unless `together`, until stop."""
        start = time.monotonic()
        phase = np.arange(self.n) / self.n
        next_state = start + phase / STATE_HZ
        next_obs = start + (np.zeros(self.n) if self.together else phase) / OBS_HZ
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


async def drive_station(
    endpoint: str, n: int, gcs_pid: int, kids: Children, *, together: bool
) -> Result:
    """The ground station at endpoint (pid gcs_pid, its processes kids) fed N simulated
    vehicles' states and camera observations, measured over WINDOW s once it lists all N
    and SETTLE s have passed; together: the N cameras report in one instant, as an
    emulator's physics tick sends them."""
    async with Bus(BusConfig(connect=(endpoint,))) as bus:
        driver = Driver(bus, n, np.random.default_rng(n), together)
        for i in range(n):
            bus.declare_presence(keys.vehicle_presence(SCENARIO.name, i + 1))
        bus.subscribe(keys.formation_command(SCENARIO.name), FormationCommand, driver.on_command)
        bus.subscribe(keys.target_estimate(SCENARIO.name), TargetEstimate, driver.on_estimate)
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
            since = bus_clock()
            await asyncio.sleep(WINDOW)
            percent = cpu.percent()
            wall = time.monotonic() - t0
            window = driver.commands[commands0:]
            members = min(len(c.members) for c in window) if window else 0
            kids.check()
            await asyncio.sleep(0.5)  # the estimates of the window's last observations
            age = np.percentile(driver.command_age[commands0:], (50, 99)) * 1e3
            obs = np.percentile(driver.latencies(since), (50, 99)) * 1e3
            return Result(
                percent[gcs_pid], len(window) / wall, members, rss_kib(gcs_pid) / 1024.0,
                percent[os.getpid()], (driver.published - published0) / wall, *age, *obs,
            )  # fmt: skip
        finally:
            stop.set()
            await task


def measure(n: int, mode: str, together: bool) -> Result:
    """One run of the ground station in `mode` (a key of MODES) fed by n vehicles."""
    endpoint = zenoh_endpoint()
    with Children() as kids:
        gcs = kids.start(
            "gcs", "gcs.cli", "gcs", "--mission", SCENARIO.name, "--headless",
            "--zenoh-listen", endpoint, *MODES[mode],
        )  # fmt: skip
        return asyncio.run(drive_station(endpoint, n, gcs.proc.pid, kids, together=together))


def _row(n: int, mode: str, r: Result, ratio: bool = False) -> str:
    """A table row; a ratio's: every column to two decimals."""
    f1, f0 = (".2f", ".2f") if ratio else (".1f", ".0f")
    return (
        f"{n:>8} {mode:>6} {r.gcs_cpu:9{f1}} {r.commands:10{f1}} {r.members:7{f0}} "
        f"{r.gcs_mib:8{f1}} {r.driver_cpu:12{f1}} {r.offered:13{f0}} {r.age50:10.2f} "
        f"{r.age99:7.2f} {r.obs50:11.2f} {r.obs99:7.2f}"
    )


def main() -> None:
    p = argparse.ArgumentParser(prog="python -m bench.gcs_load")
    p.add_argument("sizes", type=int, nargs="*", default=list(SIZES), metavar="N")
    p.add_argument("--repeat", type=int, default=1, metavar="K", help="runs per N and mode")
    p.add_argument("--staggered", action="store_true", help="observations at each one's phase")
    args = p.parse_args()
    print(f"machine: {machine_line()}")
    arrival = "each vehicle at its own phase" if args.staggered else "all N in the same instant"
    print(
        f"swarm gcs --headless in its own process, gathering off (--gather 0) and on "
        f"(--gather 0.005), alternating, median of {args.repeat}; driver: N vehicles, states "
        f"{STATE_HZ:g} Hz, observations {OBS_HZ:g} Hz each ({arrival}), presence tokens; "
        f"{WINDOW:g} s window"
    )
    print(
        f"{'vehicles':>8} {'mode':>6} {'gcs CPU %':>9} {'commands/s':>10} {'members':>7} "
        f"{'gcs MiB':>8} {'driver CPU %':>12} {'offered msg/s':>13} "
        f"{'cmd age p50/p99 ms':>18} {'obs->cmd p50/p99 ms':>19}"
    )
    for n in args.sizes:
        runs: dict[str, list[Result]] = {mode: [] for mode in MODES}
        for _ in range(args.repeat):
            for mode in MODES:
                runs[mode].append(measure(n, mode, not args.staggered))
        medians = {
            mode: Result(*np.median([astuple(r) for r in results], axis=0))
            for mode, results in runs.items()
        }
        for mode, r in medians.items():
            print(_row(n, mode, r))
        ratio = np.array(astuple(medians["on"])) / np.array(astuple(medians["off"]))
        print(_row(n, "on/off", Result(*ratio), ratio=True))
    print(
        "CPU % of one core; off: a step per observation (event-driven) and at least at "
        "10 Hz, so commands/s follows the observation rate; on: a camera round makes one "
        "step; cmd age: from the command's time stamp to its arrival at the driver (a "
        "growing age = a backlog); obs->cmd: from publishing an observation to the arrival "
        "of the estimate that fused it (the command of the same step comes with it)"
    )


if __name__ == "__main__":
    main()
