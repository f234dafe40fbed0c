"""MAVLink losses on an agent's link are measured and published: a relay drops one message
in five from the vehicle, and the agent's states on the bus say so (`mavlink_lost` against
`mavlink_received`, from the gaps in the vehicle's sequence numbers), which is what a run's
`timing` judges."""

from __future__ import annotations

import asyncio

import pytest

from tests.agent.support import agent_config, forward, ground_and_agent_buses, relayed, watch
from vehicle_link.agent import Agent
from vehicle_link.bus.schema import VehicleState
from vehicle_link.mavlink_io import Message
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(60)
MISSION = "link-loss"
SCENARIO = load_scenario("paper-1")
EVERY = 5


class DropEvery:
    """A `Relay.rewrite` that drops every EVERY-th message of the vehicle's."""

    def __init__(self) -> None:
        self.seen = 0

    def __call__(self, msg: Message) -> bytes:
        self.seen += 1
        return b"" if self.seen % EVERY == 0 else forward(msg)


async def _lossy_link(flavour: str) -> VehicleState:
    stop = asyncio.Event()
    async with (
        relayed(flavour, SCENARIO, DropEvery()) as (_fleet, _relay, url),
        ground_and_agent_buses() as (gcs, bus),
    ):
        states = watch(gcs, MISSION, 1, "state", VehicleState)
        agent = asyncio.create_task(Agent(agent_config(1, url, MISSION, SCENARIO), bus).run(stop))
        try:
            while (state := await asyncio.wait_for(states.get(), 20)).mavlink_received < 300:
                pass
        finally:
            stop.set()
            await asyncio.wait_for(agent, 20)
    return state


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_a_lossy_mavlink_link_is_measured_on_the_bus(flavour: str) -> None:
    state = asyncio.run(_lossy_link(flavour))
    share = state.mavlink_lost / (state.mavlink_lost + state.mavlink_received)
    assert share == pytest.approx(1 / EVERY, abs=0.03), (state.mavlink_lost, state.mavlink_received)
