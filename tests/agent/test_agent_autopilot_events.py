"""What real autopilots do to an agent, on the emulator's flavours (which behave as the
real ones here; the SITL tier flies the same on ArduCopter and PX4):

- ArduCopter take-off: no setpoint reaches the vehicle from NAV_TAKEOFF until it has
  climbed (one before lift-off cancels the take-off and leaves it on the ground);
- an autopilot failsafe the agent did not ask for (LAND with its STATUSTEXT): reported at
  once as "override" with the autopilot's words, the mode left to the autopilot (on
  ArduCopter not one setpoint more), then "landed" when the autopilot disarms on touchdown;
- one vehicle of `swarm agent --all` that never answers does not take the others down.
"""

from __future__ import annotations

import asyncio
import socket
from dataclasses import replace

import numpy as np
import pytest

from sim_vehicle.setpoints import Rejected, Setpoint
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
from vehicle_link.agent_command import fly_agents
from vehicle_link.autopilot import CLIMBED
from vehicle_link.bus.schema import StatusEvent, VehicleState
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.loopback import free_port, zenoh_endpoint
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(120)
MISSION = "autopilot-events"
SCENARIO = load_scenario("paper-1")
LAND_MODE = {"ardupilot": "LAND", "px4": "AUTO.LAND"}


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_takeoff_then_an_autopilot_failsafe_landing(flavour: str) -> None:
    asyncio.run(_take_off_then_failsafe(flavour))


async def _take_off_then_failsafe(flavour: str) -> None:
    async with (
        emulated(flavour, 1, SCENARIO) as (emulator, urls),
        ground_and_agent_buses() as (gcs_bus, agent_bus),
    ):
        vehicle, fleet = emulator.vehicles[0], emulator.fleet
        seen: list[tuple[float, float]] = []  # (simulated s, height above home m)
        streaming = asyncio.Event()

        def on_setpoint(_t: float, _sp: Setpoint | Rejected) -> None:
            seen.append((fleet.t, fleet.height(0)))
            streaming.set()

        vehicle.on_setpoint = on_setpoint
        events = watch(gcs_bus, MISSION, 1, "status", StatusEvent)
        states = watch(gcs_bus, MISSION, 1, "state", VehicleState)
        config = agent_config(1, urls[0], MISSION, SCENARIO)
        agent, stop = Agent(config, agent_bus), asyncio.Event()
        async with asyncio.TaskGroup() as tasks:
            run = tasks.create_task(agent.run(stop))
            publisher = tasks.create_task(
                publish_formation(gcs_bus, MISSION, [1], Centre((0.0, 0.0, 10.0)), k_r=0.0)
            )
            async with asyncio.timeout(60):
                while "launched" not in (await events.get()).detail:
                    pass
                await until_status(events, "flying")
                await streaming.wait()
                while (await states.get()).p[2] < SCENARIO.envelope.altitude_floor:
                    pass  # in the air
            assert vehicle.armed
            if flavour == "ardupilot":  # not one setpoint before the climb was done
                assert seen and seen[0][1] >= CLIMBED * config.takeoff_altitude - 0.05
                assert vehicle.setpoints_ignored == 0
            else:  # PX4 enters OFFBOARD only on a stream: they flowed from the ground
                assert seen[0][1] < 0.05
            # the autopilot lands on its own: the agent says so at once and lets it
            emulator.failsafe(0, LAND_MODE[flavour], "Failsafe: blind land")
            async with asyncio.timeout(5):
                said = await until_status(events, "flying")  # the relayed STATUSTEXT
                while "Failsafe: blind land" not in said.detail:
                    said = await events.get()
                override = await until_status(events, "override")
            assert said.detail == "autopilot CRITICAL: Failsafe: blind land"
            assert override.detail.startswith(LAND_MODE[flavour])
            sent = agent.setpoints_sent
            async with asyncio.timeout(30):
                landed = await until_status(events, "landed")
            assert "disarmed by the autopilot" in landed.detail and not vehicle.armed
            assert vehicle.mode_name == LAND_MODE[flavour]  # the agent never took it back
            if flavour == "ardupilot":
                assert agent.setpoints_sent == sent  # not one setpoint after the failsafe
            else:  # PX4 ignores them outside OFFBOARD and needs them to enter it again
                assert agent.setpoints_sent > sent
            assert np.isclose(fleet.height(0), 0.0, atol=0.05)
            stop.set()
            await run
            publisher.cancel()


def test_a_vehicle_that_never_answers_does_not_ground_the_others(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """`swarm agent --all`'s agents: vehicle 2's link has no autopilot (no heartbeat within
    its connect timeout), vehicle 3's TCP autopilot refuses the connection for as long;
    vehicle 1 launches and flies on after vehicle 2's agent failed, and each failure names
    its vehicle and why, in one line."""
    asyncio.run(_one_silent_vehicle(caplog))


async def _one_silent_vehicle(caplog: pytest.LogCaptureFixture) -> None:
    endpoint = zenoh_endpoint()
    async with (
        emulated("px4", 1, SCENARIO) as (_emulator, urls),
        Bus(BusConfig(listen=(endpoint,))) as gcs_bus,
    ):
        silent = f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}"
        refused = f"tcp:127.0.0.1:{free_port()}"  # nobody listens: the connection is refused
        agents = [
            (replace(agent_config(vid, url, MISSION, SCENARIO), connect_timeout=2.0), config)
            for vid, url, config in (
                (1, urls[0], BusConfig(connect=(endpoint,))),
                (2, silent, BusConfig(connect=(endpoint,))),
                (3, refused, BusConfig(connect=(endpoint,))),
            )
        ]
        states = watch(gcs_bus, MISSION, 1, "state", VehicleState)
        stop = asyncio.Event()
        async with asyncio.TaskGroup() as tasks:
            flying = tasks.create_task(fly_agents(agents, stop))
            publisher = tasks.create_task(
                publish_formation(gcs_bus, MISSION, [1], Centre((0.0, 0.0, 10.0)), k_r=0.0)
            )
            async with asyncio.timeout(60):
                while True:  # vehicle 1 flies on, a second after vehicle 2's agent failed
                    state = await states.get()
                    failed = [r.created for r in caplog.records if "agent failed" in r.message]
                    if failed and state.status == "flying" and state.t > failed[0] + 1.0:
                        break
            assert state.armed and not flying.done()
            stop.set()
            failures = await flying
            publisher.cancel()
        assert sorted(str(f) for f in failures) == [
            "vehicle 2: no autopilot heartbeat on " + silent,
            f"vehicle 3: no autopilot on {refused} in 2 s: Connection refused",
        ]
