"""A bus watcher that runs as its own process (so it can sit on any host, e.g. inside a
network namespace): `python -m tests.e2e.bus_watch MISSION ENDPOINT [--zenoh-config F]`.

It prints "watching" once its client session is open, then one JSON line per formation
command: t (bus clock, s), members, r (commanded centre to the estimated target, m),
r_formation (centroid of the members' reported positions to the estimate, m; null until
every member has reported), status (of the estimate). `Watch` reads those lines in a test.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tests.procs import Child
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand, TargetEstimate, VehicleState
from vehicle_link.bus.zenoh_io import Bus, BusConfig


@dataclass(frozen=True)
class Sample:
    t: float
    members: tuple[int, ...]
    r: float | None
    r_formation: float | None


def _line(
    command: FormationCommand,
    estimate: TargetEstimate | None,
    states: dict[int, VehicleState],
) -> dict[str, Any]:
    r = r_formation = None
    if estimate is not None:
        target = np.array(estimate.x[:2])
        r = float(np.hypot(*(np.array(command.centre[:2]) - target)))
        if command.members and all(m in states for m in command.members):
            centroid = np.mean([states[m].p[:2] for m in command.members], axis=0)
            r_formation = float(np.hypot(*(centroid - target)))
    return {
        "t": command.t,
        "members": list(command.members),
        "r": r,
        "r_formation": r_formation,
        "status": None if estimate is None else estimate.status,
    }


async def _watch(mission: str, config: BusConfig) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    latest: dict[str, TargetEstimate] = {}
    states: dict[int, VehicleState] = {}

    def on_command(_key: str, command: FormationCommand) -> None:
        print(json.dumps(_line(command, latest.get("estimate"), states)), flush=True)

    async with Bus(config) as bus:
        bus.subscribe(
            keys.target_estimate(mission),
            TargetEstimate,
            lambda _k, e: latest.__setitem__("estimate", e),
        )
        bus.subscribe(
            keys.vehicle(mission, "*", "state"),
            VehicleState,
            lambda _k, s: states.__setitem__(s.id, s),
        )
        bus.subscribe(keys.formation_command(mission), FormationCommand, on_command)
        print("watching", flush=True)
        await stop.wait()


class Watch:
    """The samples of a running watcher, read as they come."""

    def __init__(self, child: Child) -> None:
        self.child = child

    def samples(self) -> list[Sample]:
        out = []
        for line in self.child.stdout:
            if line.startswith("{"):
                d = json.loads(line)
                out.append(Sample(d["t"], tuple(d["members"]), d["r"], d["r_formation"]))
        return out

    def window(
        self,
        members: tuple[int, ...],
        settle: float,
        length: float,
        timeout: float,
        strict: bool = True,
    ) -> list[Sample]:
        """The samples of the `length` s that follow `settle` s from the first command with
        exactly `members` (strict: every command since then has them, a different one starts
        the count again); waits up to timeout s."""
        start: list[float] = []

        def done(line: str) -> bool:
            if not line.startswith("{"):
                return False
            d = json.loads(line)
            if tuple(d["members"]) != members or d["r_formation"] is None:
                if strict:
                    start.clear()
                return False
            if not start:
                start.append(d["t"])
            return bool(d["t"] - start[0] >= settle + length)

        end = json.loads(self.child.wait_for(done, timeout))["t"]
        return [s for s in self.samples() if end - length <= s.t <= end]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("mission")
    p.add_argument("endpoint")
    p.add_argument("--zenoh-config", type=Path)
    args = p.parse_args()
    config = BusConfig(mode="client", connect=(args.endpoint,), config_file=args.zenoh_config)
    asyncio.run(_watch(args.mission, config))


if __name__ == "__main__":
    main()
