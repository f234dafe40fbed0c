"""The emulator predicts SITL: the mission a SITL flight flew (its flight folder's copy,
which names the vehicle profile fitted to that autopilot) flown again on the emulator, of
that autopilot's flavour, gives the same formation within stated bounds, from each run's
own metrics (the last window of gcs.metrics).

The bounds are what the profiles do not model, measured: PX4 SIH's EKF wanders 0.2-0.4 m
off the truth (its velocity 0.2-0.4 m/s), which the agents' laws see and the emulator's
exact reports do not.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.sitl.conftest import DURATION, SitlFlight
from tests.sitl.support import fly_up
from vehicle_link.mission.loader import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

#: metric: the largest |SITL - emulator| allowed.
BOUNDS = {
    "last_sphere_radius_error_mean": 0.12,
    "last_thomson_energy_ratio_mean": 0.06,
    "last_centroid_offset_mean": 0.35,
    "orbit_radius_error_mean": 0.1,
    "min_separation": 0.15,
}


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_the_emulator_flies_the_sitl_mission_as_sitl_does(
    autopilot: str, sitl_flight: SitlFlight, tmp_path: Path
) -> None:
    folder, real = sitl_flight(autopilot, "paper-1")
    mission = folder / "scenario.toml"
    profile = load_scenario(mission).vehicle.profile
    assert profile != "point-mass", "the SITL flight's mission names its fitted profile"
    _, emulated = fly_up(mission, "emulator", tmp_path, DURATION["paper-1"], flavour=autopilot)
    assert emulated["vehicles"] == "emulator"
    table = "\n".join(
        f"{key}: SITL {real[key]:.3f}, emulator ({profile}) {emulated[key]:.3f}" for key in BOUNDS
    )
    print(table)
    for key, bound in BOUNDS.items():
        assert abs(real[key] - emulated[key]) <= bound, table
