"""Four agents in one process (`swarm agent --all` style) form the tetrahedron around a
centre command from a test publisher; measured from the vehicles' reported positions."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from tests.agent.support import emulated, ground_and_agent_buses
from vehicle_link.agent import Agent, AgentConfig
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand, VehicleState, bus_clock
from vehicle_link.bus.zenoh_io import Bus
from vehicle_link.control import ControlParams
from vehicle_link.laws.formation import thomson_ratio
from vehicle_link.mavlink_io import LinkConfig
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(180)
SCENARIO = load_scenario("paper-1")
MISSION = "tetra"
CENTRE = (0.0, 0.0, 12.0)


async def _publish(bus: Bus) -> None:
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
                members=(1, 2, 3, 4),
                r_a=2.0,
                k_s=1.0,
                k_r=5.0,
                saturation=3.0,
            ),
        )
        await asyncio.sleep(0.1)  # the command rate


async def _tetrahedron(flavour: str) -> float:
    control = ControlParams(envelope=SCENARIO.envelope, avoidance=SCENARIO.avoidance)
    latest: dict[int, VehicleState] = {}
    stop = asyncio.Event()
    async with emulated(flavour, 4, SCENARIO) as (_, urls):
        configs = [
            AgentConfig(
                vehicle_id=i + 1,
                mission=MISSION,
                origin=SCENARIO.origin,
                control=control,
                link=LinkConfig(url),
            )
            for i, url in enumerate(urls)
        ]
        async with (
            ground_and_agent_buses() as (gcs, agents_bus),
            asyncio.TaskGroup() as tasks,
        ):
            settled = asyncio.Event()
            ratios: list[float] = []

            def on_state(_key: str, state: VehicleState) -> None:
                latest[state.id] = state
                if len(latest) == 4 and all(s.status == "flying" for s in latest.values()):
                    p = np.array([latest[i].p for i in range(1, 5)])
                    ratios.append(float(thomson_ratio(p, np.array(CENTRE))))  # type: ignore[arg-type]
                    if len(ratios) > 40 and max(ratios[-40:]) <= 1.01:
                        settled.set()

            gcs.subscribe(keys.vehicle(MISSION, "*", "state"), VehicleState, on_state)
            for config in configs:
                tasks.create_task(Agent(config, agents_bus).run(stop))
            publisher = tasks.create_task(_publish(gcs))
            try:
                await asyncio.wait_for(settled.wait(), 120.0)
                return max(ratios[-40:])
            finally:
                publisher.cancel()
                stop.set()


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_four_agents_form_the_tetrahedron(flavour: str) -> None:
    assert asyncio.run(_tetrahedron(flavour)) <= 1.01
