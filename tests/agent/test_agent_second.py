"""A second agent for a vehicle that already has one on the bus is refused at once, with a
message that says so; one for the same vehicle after the first one's session ended flies."""

from __future__ import annotations

import asyncio

import pytest

from tests.agent.support import agent_config, emulated, ground_and_agent_buses, until_status, watch
from vehicle_link.agent import Agent
from vehicle_link.bus import keys
from vehicle_link.bus.schema import StatusEvent
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(60)
MISSION = "second-agent"
SCENARIO = load_scenario("paper-1")


async def _second_agent() -> None:
    async with emulated("px4") as (_, urls), ground_and_agent_buses() as (gcs, bus):
        events = watch(gcs, MISSION, 1, "status", StatusEvent)
        stop = asyncio.Event()
        first = Agent(agent_config(1, urls[0], MISSION, SCENARIO), bus)
        flying = asyncio.create_task(first.run(stop))
        try:
            await asyncio.wait_for(until_status(events, "ready"), 20)
            second = Agent(agent_config(1, urls[0], MISSION, SCENARIO), gcs)
            with pytest.raises(RuntimeError, match="another agent already flies vehicle 1"):
                await asyncio.wait_for(second.run(asyncio.Event()), 20)
            assert first.status == "ready"  # the first agent never noticed
        finally:
            stop.set()
            await asyncio.wait_for(flying, 20)


async def _after_the_previous() -> None:
    async with emulated("px4") as (_, urls), ground_and_agent_buses() as (gcs, bus):
        events = watch(gcs, MISSION, 1, "status", StatusEvent)
        presence = keys.vehicle_presence(MISSION, 1)
        endpoint = bus.config.connect[0]
        async with Bus(BusConfig(connect=(endpoint,))) as previous:
            stop = asyncio.Event()
            first = asyncio.create_task(
                Agent(agent_config(1, urls[0], MISSION, SCENARIO), previous).run(stop)
            )
            await asyncio.wait_for(until_status(events, "ready"), 20)
            assert await gcs.alive(presence) == [presence]
            stop.set()
            await asyncio.wait_for(first, 20)
        stop = asyncio.Event()
        again = asyncio.create_task(
            Agent(agent_config(1, urls[0], MISSION, SCENARIO), bus).run(stop)
        )
        try:
            await asyncio.wait_for(until_status(events, "ready"), 20)
        finally:
            stop.set()
            await asyncio.wait_for(again, 20)


def test_a_second_agent_for_a_flown_vehicle_is_refused() -> None:
    asyncio.run(_second_agent())


def test_an_agent_after_the_previous_one_left_flies() -> None:
    """The first agent's session closes (a stopped or killed process); the next agent for
    that vehicle is taken at once."""
    asyncio.run(_after_the_previous())
