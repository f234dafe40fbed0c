"""The whole system as a user starts it: `swarm emulate`, `swarm gcs` and `swarm agent
--all` as separate processes on loopback (MAVLink over TCP, Zenoh peers with explicit
endpoints). A watcher on the bus checks that the target is estimated, every vehicle is a
member of the formation, and the commanded centre orbits the estimated target at r_d."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from tests.netutil import free_port_block, zenoh_endpoint
from tests.procs import Child, processes, swarm
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand, TargetEstimate
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(150)
SCENARIO = load_scenario("paper-1")
SETTLE, WINDOW = 30.0, 5.0  # s on the bus clock


async def _watch(endpoint: str, procs: list[Child]) -> list[float]:
    """Orbit radii of the commanded centre around the estimate over the WINDOW seconds that
    follow SETTLE seconds with all four vehicles members."""
    radii: list[tuple[float, float]] = []  # (command time, radius)
    done = asyncio.Event()
    latest: dict[str, TargetEstimate] = {}

    def on_command(_key: str, command: FormationCommand) -> None:
        estimate = latest.get("estimate")
        if command.members != (1, 2, 3, 4) or estimate is None:
            return
        r = float(np.hypot(*(np.array(command.centre[:2]) - estimate.x[:2])))
        radii.append((command.t, r))
        if command.t - radii[0][0] >= SETTLE + WINDOW:
            done.set()

    async with Bus(BusConfig(connect=(endpoint,))) as bus:
        bus.subscribe(
            keys.target_estimate(SCENARIO.name),
            TargetEstimate,
            lambda _k, e: latest.__setitem__("estimate", e),
        )
        bus.subscribe(keys.formation_command(SCENARIO.name), FormationCommand, on_command)
        async with asyncio.timeout(110):
            while not done.is_set():
                assert all(p.alive() for p in procs), "a process died"
                await asyncio.sleep(0.5)  # polling the children, not synchronising
        estimate = latest["estimate"]
        assert np.hypot(*(np.array(estimate.x[:2]) - SCENARIO.targets[0].position)) < 1.0
        assert estimate.status == "confirmed"
    start = radii[-1][0] - WINDOW
    return [r for t, r in radii if t >= start]


def test_emulator_ground_station_and_agents_fly_the_orbit() -> None:
    base = free_port_block(4, 10)
    endpoint = zenoh_endpoint()
    with processes(
        swarm("emulate", "--count", "4", "--scenario", "paper-1", "--base-port", str(base)),
        swarm("gcs", "--mission", "paper-1", "--headless", "--zenoh-listen", endpoint),
        swarm(
            "agent",
            "--all",
            "--mission",
            "paper-1",
            "--base-port",
            str(base),
            "--zenoh-connect",
            endpoint,
        ),
    ) as procs:
        radii = asyncio.run(_watch(endpoint, procs))
    # the centre circles the estimate at r_d (the estimate's own noise included)
    assert np.max(np.abs(np.array(radii) - SCENARIO.guidance.r_d)) < 0.3
    for proc in procs:
        assert proc.returncode == 0, proc.tail()
