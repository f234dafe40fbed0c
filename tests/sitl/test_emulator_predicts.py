"""The emulator predicts SITL: the mission a SITL flight flew (its flight folder's copy,
which names the vehicle profile fitted to that autopilot) flown again on the emulator, of
that autopilot's flavour, gives the same formation within stated bounds, from each run's
own metrics (the last window of gcs.metrics).

Measured (paper-1, last 60 s; SITL / emulator with the profile):

- PX4 SIH: sphere error 0.10 / 0.03 m, Thomson ratio 1.029 / 1.000, centroid offset 0.36 /
  0.05 m, min separation 1.02 / 1.01 m. What the profile does not model: PX4 SIH's EKF
  wanders 0.2-0.4 m off the truth (its velocity 0.2-0.4 m/s), which the agents' laws see
  and the emulator's exact reports do not; the bounds say how much that is.
- ArduCopter: sphere error 0.08 / 1.20 m, Thomson 1.003 / 1.47, centroid 0.16 / 1.83 m.
  The profile answers a 3 m/s step as ArduCopter does, but as a dead time, which delays
  every command; ArduCopter shapes a step (jerk- and acceleration-limited) and follows a
  smooth command with its acceleration fed forward almost at once (it trailed an orbiting
  centre by 0.06 m). A known gap, held here as a strict expected failure: the test fails
  once the emulator predicts ArduCopter, and the mark must go then.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.sitl.conftest import DURATION, SitlFlight
from tests.sitl.support import fly_up
from vehicle_link.mission.loader import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

#: metric: the largest |SITL - emulator| allowed (PX4 SIH's EKF wander, measured above).
BOUNDS = {
    "last_sphere_radius_error_mean": 0.15,
    "last_thomson_energy_ratio_mean": 0.06,
    "last_centroid_offset_mean": 0.45,
    "orbit_radius_error_mean": 0.1,
    "min_separation": 0.15,
}


ARDUCOPTER_GAP = pytest.mark.xfail(
    strict=True,
    reason="arducopter-sitl models ArduCopter's step as a dead time: the emulated formation "
    "is far worse than ArduCopter SITL's (sphere error 1.20 m against 0.08 m)",
)


@pytest.mark.parametrize("autopilot", [pytest.param("ardupilot", marks=ARDUCOPTER_GAP), "px4"])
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
