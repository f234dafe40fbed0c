"""`swarm response`'s flight on the emulator over real MAVLink sockets: the numbers it reads
off an emulated ArduCopter (point mass, GUID_TIMEOUT 1 s), and a step the mission's
geofence would clip refused as not measured, with the vehicle landed before it ends."""

from __future__ import annotations

import asyncio
import dataclasses

import pytest

from sim_vehicle.emulator import Emulator
from tests.agent.support import serving
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import Scenario
from vehicle_link.response import Response
from vehicle_link.response_command import ManoeuvreError, Plan, measure

pytestmark = pytest.mark.timeout(180)
SCENARIO = load_scenario("paper-1")
PLAN = Plan(altitude=5.0, hover=2.0, speed=3.0, step_time=2.0)


async def _fly(scenario: Scenario, plan: Plan) -> tuple[Response | ManoeuvreError, Emulator]:
    """The response flight on one emulated ArduCopter; what it measured or why it failed."""
    async with serving("ardupilot", 1, SCENARIO) as (fleet, (url,)):
        fleet.emulator.vehicles[0].params["GUID_TIMEOUT"] = 1.0
        measured: Response | ManoeuvreError
        try:
            measured = await measure(url, scenario, plan, 10.0)
        except* ManoeuvreError as group:
            failure = group.exceptions[0]
            assert isinstance(failure, ManoeuvreError)
            measured = failure
        return measured, fleet.emulator


def test_the_response_of_an_emulated_arducopter() -> None:
    measured, _ = asyncio.run(_fly(SCENARIO, PLAN))
    assert isinstance(measured, Response), measured
    m = measured
    print(m.as_dict())
    assert m.stop_mode == "GUIDED"
    assert m.hover_drift < 0.05  # no wind: a point mass stays put
    # the point mass answers a step at once, then at its time constant (0.3 s): 0.03 s and
    # 0.69 s, seen up to one report (20 Hz) and one setpoint tick later
    assert 0.0 < m.step_t10 < 0.25 and 0.5 < m.step_t90 < 1.0
    # 1 s more at 3 m/s (GUID_TIMEOUT), then the brake
    assert 3.0 < m.stop_distance < 5.0
    assert m.descent_rate == pytest.approx(0.5, abs=0.05)  # LAND_SPEED 50 cm/s
    assert 1.5 < m.climb_rate <= 2.5  # WPNAV_SPEED_UP 250 cm/s at WPNAV_ACCEL_Z


def test_a_step_the_geofence_clips_is_refused_and_the_vehicle_lands() -> None:
    x, y, _ = SCENARIO.vehicles[0].position
    centre = (x + 3.0, y)  # the step goes towards it, 3 m away; the fence 4 m beyond
    fence = dataclasses.replace(SCENARIO.envelope, fence_radius=4.0, fence_centre=centre)
    small = dataclasses.replace(SCENARIO, envelope=fence)
    failure, emulator = asyncio.run(_fly(small, PLAN))
    assert isinstance(failure, ManoeuvreError)
    assert "the envelope changed" in str(failure) and "setpoints" in str(failure)
    assert not emulator.fleet.armed[0] and emulator.fleet.on_ground(0)
