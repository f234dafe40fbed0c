"""An agent whose mission's vehicle takes anchored setpoints (`[vehicle] anchor`), over real
sockets: the emulator (PX4 flavour, MAVLink over UDP loopback) decodes position + velocity
setpoints (SET_POSITION_TARGET_GLOBAL_INT) whose position stays within the anchor's reach
of the vehicle, and the vehicle reaches the formation's sphere on them."""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from sim_vehicle.setpoints import Setpoint
from tests.agent.support import (
    R_A,
    Centre,
    agent_config,
    emulated,
    ground_and_agent_buses,
    publish_formation,
    watch,
)
from vehicle_link.agent import Agent
from vehicle_link.bus.schema import VehicleState
from vehicle_link.laws.staging import STATION_GAIN, STATION_INTEGRAL_SPEED
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(120)
MISSION = "anchored"
SCENARIO = load_scenario("paper-1")
REACH = 1.0  # m


async def _fly(
    centre: Centre, members: list[int], steady: Callable[[VehicleState], bool], **control: Any
) -> list[tuple[Setpoint, np.ndarray, bool]]:
    """Fly the agent (its control parameters changed by `control`) under a formation of
    `members` around `centre` until 20 states in a row are `steady`: the setpoint the
    vehicle last received at each state, its position then, and whether that state was."""
    stop = asyncio.Event()
    seen: list[tuple[Setpoint, np.ndarray, bool]] = []
    async with emulated("px4", 1, SCENARIO) as (emulator, urls):
        config = agent_config(1, urls[0], MISSION, SCENARIO)
        config = dataclasses.replace(
            config, control=dataclasses.replace(config.control, anchor=REACH, **control)
        )
        vehicle, fleet = emulator.vehicles[0], emulator.fleet
        async with (
            ground_and_agent_buses() as (gcs_bus, agent_bus),
            asyncio.TaskGroup() as tasks,
        ):
            states = watch(gcs_bus, MISSION, 1, "state", VehicleState)
            tasks.create_task(Agent(config, agent_bus).run(stop))
            publisher = tasks.create_task(publish_formation(gcs_bus, MISSION, members, centre))
            try:
                in_a_row = 0
                async with asyncio.timeout(60):
                    while in_a_row < 20:
                        state = await states.get()
                        now_steady = steady(state)
                        in_a_row = in_a_row + 1 if now_steady else 0
                        setpoint = vehicle.last_setpoint
                        if isinstance(setpoint, Setpoint):
                            seen.append((setpoint, fleet.p[0].copy(), now_steady))
            finally:
                publisher.cancel()
                stop.set()
    return seen


def test_anchored_setpoints_carry_a_position_near_the_vehicle() -> None:
    centre = Centre((0.0, 0.0, 10.0), (0.5, 0.0, 0.0))

    def on_sphere(state: VehicleState) -> bool:
        r = np.linalg.norm(np.array(state.p) - centre.at(state.t))
        return bool(abs(r - R_A) < 0.15) and state.status == "flying"

    seen = [(s, p) for s, p, steady in asyncio.run(_fly(centre, [1], on_sphere)) if steady]
    assert len(seen) >= 20
    offsets = []
    for setpoint, p in seen:
        assert setpoint.kind.startswith("pos+vel"), setpoint.kind
        assert setpoint.position is not None
        offsets.append(float(np.linalg.norm(setpoint.position - p)))
    assert max(offsets) <= REACH + 0.1  # + a tick's motion
    assert max(offsets) > 0.01  # the reference runs with the setpoints, not pinned to p


def test_a_staging_vehicle_holds_its_start_position_by_position_setpoints() -> None:
    """Far from its start position the vehicle flies velocity setpoints to it; within the
    anchor's reach it is sent the position that holds it there (the start position, moved
    by the hold's integral) with no velocity, and the autopilot's own position loop holds
    it within 5 cm."""
    start = SCENARIO.start_positions()[0]
    station = (float(start[0]) + 2.5, float(start[1]), float(start[2]))

    def held(state: VehicleState) -> bool:
        near = np.linalg.norm(np.subtract(state.p, station)) < 0.05
        return bool(near) and state.status == "staging"

    flown = asyncio.run(_fly(Centre((0.0, 0.0, 10.0)), [], held, station=station))
    seen = [(s, p) for s, p, _ in flown]
    far = [s for s, p in seen if np.linalg.norm(p - station) > REACH + 0.2]
    near = [s for s, p in seen if np.linalg.norm(p - station) < REACH - 0.2]
    assert far and near
    assert all(s.position is None for s in far), {s.kind for s in far}
    bound = STATION_INTEGRAL_SPEED / STATION_GAIN  # the integral's share of the position
    for setpoint in near:
        assert setpoint.kind.startswith("pos+vel"), setpoint.kind
        assert setpoint.position is not None and setpoint.velocity is not None
        assert np.linalg.norm(setpoint.position - station) <= bound + 1e-6
        np.testing.assert_allclose(setpoint.velocity, 0.0, atol=1e-6)
