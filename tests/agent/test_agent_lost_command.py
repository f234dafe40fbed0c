"""The lost-command failsafe flown: one agent with a short t_lost over the real emulator and
real Zenoh peers. The ground station's publisher stops; the agent holds within t_cmd + 0.5 s,
then after t_lost lands, returns to launch or keeps holding, as `lost_action` says."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.agent.support import (
    Centre,
    agent_config,
    emulated,
    ground_and_agent_buses,
    publish_formation,
    until_status,
    watch,
)
from vehicle_link.agent import Agent
from vehicle_link.bus.schema import StatusEvent, VehicleState, bus_clock
from vehicle_link.failsafe import FailsafeParams
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(120)
MISSION = "lost-command"
SCENARIO = load_scenario("paper-1")
T_CMD, T_LOST = 1.0, 2.0
#: Vehicle 1's home is below the centre: it climbs to the sphere's bottom, 3 m up, and the
#: publisher stops once it is above the envelope's 2 m floor (a short landing after).
CENTRE = Centre((2.0, 2.0, 5.0))
CLIMBED = 2.5  # m


async def _until_flying_above(states: asyncio.Queue[VehicleState], height: float) -> None:
    while not ((s := await states.get()).status == "flying" and s.p[2] > height):
        pass


async def _lose_the_command(flavour: str, action: str, mode: str) -> None:
    stop = asyncio.Event()
    clock = asyncio.get_running_loop().time
    failsafe = FailsafeParams(t_cmd=T_CMD, t_lost=T_LOST, lost_action=action)
    async with (
        emulated(flavour, 1, SCENARIO) as (emulator, urls),
        ground_and_agent_buses() as (gcs, agent_bus),
        asyncio.TaskGroup() as tasks,
    ):
        states = watch(gcs, MISSION, 1, "state", VehicleState)
        events = watch(gcs, MISSION, 1, "status", StatusEvent)
        agent = Agent(agent_config(1, urls[0], MISSION, SCENARIO, failsafe=failsafe), agent_bus)
        tasks.create_task(agent.run(stop))
        publisher = tasks.create_task(publish_formation(gcs, MISSION, (1,), CENTRE))
        try:
            async with asyncio.timeout(40):
                await _until_flying_above(states, CLIMBED)
            publisher.cancel()
            quiet, quiet_t = clock(), bus_clock()
            async with asyncio.timeout(T_CMD + 0.5):
                await until_status(events, "holding")
            while (await states.get()).status != "holding":
                pass  # the states published before the hold
            if action == "hold":
                await _keeps_holding(agent, states, events, quiet_t, mode)
                return
            async with asyncio.timeout(T_LOST):
                landing = await until_status(events, "landing")
            assert T_LOST - 0.2 < clock() - quiet < T_LOST + 0.5
            assert landing.detail.startswith("formation command lost for")
            accepted = await events.get()  # the autopilot's answer, reported
            assert accepted.status == "landing"
            assert accepted.detail.endswith(f"{action} MAV_RESULT_ACCEPTED"), accepted
            sent = agent.setpoints_sent
            async with asyncio.timeout(5):
                while (state := await states.get()).mode != mode:
                    pass
            assert state.status == "landing"
            for _ in range(10):  # 0.5 s of states: the autopilot flies its own descent
                assert (await states.get()).mode == mode
            assert agent.setpoints_sent == sent  # no setpoints once the autopilot took over
            if action == "land":
                async with asyncio.timeout(30):
                    await until_status(events, "landed")
                while (state := await states.get()).status != "landed":
                    pass
                assert not state.armed and not emulator.vehicles[0].armed
                link = agent._link
                assert link is not None
                on_ground = await link.wait_message(
                    "EXTENDED_SYS_STATE",
                    5.0,
                    lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
                )
                assert on_ground is not None  # as the autopilot reports it
        finally:
            publisher.cancel()
            stop.set()


async def _keeps_holding(
    agent: Agent,
    states: asyncio.Queue[VehicleState],
    events: asyncio.Queue[StatusEvent],
    quiet_t: float,
    mode: str,
) -> None:
    """Past t_lost the agent still holds: setpoints stream, the mode stays, the vehicle
    stops."""
    sent = agent.setpoints_sent
    async with asyncio.timeout(T_LOST + 5):
        while (state := await states.get()).t < quiet_t + T_LOST + 1.0:
            assert state.status == "holding" and state.mode == mode
    assert np.linalg.norm(state.v) < 0.1
    assert agent.setpoints_sent - sent > 0.9 * agent.config.rate * T_LOST
    assert all(event.status == "holding" for event in _drain(events))


def _drain(queue: asyncio.Queue[StatusEvent]) -> list[StatusEvent]:
    items = []
    while not queue.empty():
        items.append(queue.get_nowait())
    return items


@pytest.mark.parametrize(
    ("flavour", "action", "mode"),
    [
        ("ardupilot", "land", "LAND"),
        ("px4", "land", "AUTO.LAND"),
        ("px4", "rtl", "AUTO.RTL"),
        ("ardupilot", "rtl", "RTL"),
        ("ardupilot", "hold", "GUIDED"),
    ],
)
def test_after_t_lost_the_agent_lands_returns_or_keeps_holding(
    flavour: str, action: str, mode: str
) -> None:
    asyncio.run(_lose_the_command(flavour, action, mode))
