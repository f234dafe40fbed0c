"""Reconnect and resume over real sockets. An agent flying in the formation loses its
vehicle and reports `link-lost` within 3.5 s; then either a new emulator serves the same
port (a new vehicle, on the ground, disarmed, at its home) and the agent launches it again,
or a relay that had gone silent passes the traffic again (the vehicle is still in the air)
and the agent resumes; either way the vehicle is back on the formation sphere."""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import Awaitable, Callable

import numpy as np
import pytest

from tests.agent.support import (
    R_A,
    Centre,
    Relay,
    Serving,
    agent_config,
    ground_and_agent_buses,
    publish_formation,
    serving,
    watch,
)
from tests.netutil import free_port
from vehicle_link.agent import Agent
from vehicle_link.bus.schema import StatusEvent, VehicleState
from vehicle_link.failsafe import FailsafeParams
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(150)
MISSION = "reconnect"
SCENARIO = load_scenario("paper-1")
CENTRE = Centre((0.0, 0.0, 10.0))


async def until_status(events: asyncio.Queue[StatusEvent], status: str) -> StatusEvent:
    while (event := await events.get()).status != status:
        pass
    return event


async def until_on_sphere(states: asyncio.Queue[VehicleState], since: float) -> VehicleState:
    """The vehicle's state once 20 successive states after `since` are flying on the sphere."""
    on_sphere = 0
    while on_sphere < 20:
        state = await states.get()
        r = float(np.linalg.norm(np.subtract(state.p, CENTRE.at(state.t))))
        good = state.t > since and state.status == "flying" and abs(r - R_A) < 0.15
        on_sphere = on_sphere + 1 if good else 0
    return state


async def _lose_and_recover(
    url: str,
    cut: Callable[[], Awaitable[None]],
    restore: Callable[[], Awaitable[None]],
    back: tuple[str, ...],
) -> VehicleState:
    """Fly to the sphere, cut the link, restore it: the status events that follow carry
    `back` (in order) and the vehicle is on the sphere again; returns its state then."""
    stop = asyncio.Event()
    clock = asyncio.get_running_loop().time
    failsafe = FailsafeParams(t_cmd=1.0, t_lost=60.0)
    async with (
        ground_and_agent_buses() as (gcs, agent_bus),
        asyncio.TaskGroup() as tasks,
    ):
        states = watch(gcs, MISSION, 1, "state", VehicleState)
        events = watch(gcs, MISSION, 1, "status", StatusEvent)
        config = agent_config(1, url, MISSION, SCENARIO, failsafe=failsafe)
        tasks.create_task(Agent(config, agent_bus).run(stop))
        publisher = tasks.create_task(publish_formation(gcs, MISSION, (1,), CENTRE))
        try:
            async with asyncio.timeout(60):
                await until_on_sphere(states, 0.0)
            await cut()
            gone = clock()
            async with asyncio.timeout(10):
                lost = await until_status(events, "link-lost")
            assert clock() - gone < 3.5, lost
            await restore()
            async with asyncio.timeout(60):
                for detail in back:
                    while detail not in (await events.get()).detail:
                        pass
                return await until_on_sphere(states, lost.t)
        finally:
            publisher.cancel()
            stop.set()


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_agent_relaunches_a_restarted_vehicle_and_rejoins(flavour: str) -> None:
    async def scenario() -> None:
        async with serving(flavour, 1, SCENARIO) as (fleet, urls):
            back = ("on the ground disarmed: launching again", "launched, MAV_RESULT_ACCEPTED")
            state = await _lose_and_recover(urls[0], fleet.stop, fleet.start, back)
            assert state.armed
            vehicle = fleet.emulator.fleet
            assert vehicle.armed[0] and vehicle.p[0, 2] > 5.0  # the new vehicle flies

    asyncio.run(scenario())


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_agent_resumes_a_vehicle_still_in_the_air_when_its_link_comes_back(flavour: str) -> None:
    """ArduPilot stays in GUIDED (it brakes after GUID_TIMEOUT); PX4 leaves OFFBOARD after
    COM_OF_LOSS_T and the agent switches it back."""

    async def scenario() -> None:
        async with contextlib.AsyncExitStack() as stack:
            fleet: Serving
            if flavour == "ardupilot":
                fleet, urls = await stack.enter_async_context(serving(flavour, 1, SCENARIO))
                upstream = int(urls[0].rpartition(":")[2])
                relay = await stack.enter_async_context(Relay(socket.SOCK_STREAM, upstream))
                url = f"tcp:127.0.0.1:{relay.port}"
                back: tuple[str, ...] = ("GUIDED, in the air: resuming",)
            else:
                agent_port = free_port(socket.SOCK_DGRAM)
                relay = await stack.enter_async_context(Relay(socket.SOCK_DGRAM, agent_port))
                fleet, _ = await stack.enter_async_context(
                    serving(flavour, 1, SCENARIO, base_port=relay.port)
                )
                url = f"udpin:127.0.0.1:{agent_port}"
                back = ("in the air: resuming", "setpoint flight: MAV_RESULT_ACCEPTED")

            async def cut() -> None:
                relay.paused = True

            async def restore() -> None:
                relay.paused = False

            await _lose_and_recover(url, cut, restore, back)
            assert fleet.emulator.fleet.p[0, 2] > 5.0

    asyncio.run(scenario())
