"""The emulator predicts SITL: the mission a SITL flight flew (its flight folder's copy,
which names the vehicle profile fitted to that autopilot) flown again on the emulator, of
that autopilot's flavour, gives the same formation within stated bounds, from each run's
own metrics (the last window of gcs.metrics).

Measured (last 60 s; SITL / emulator with the profile), paper-1:

- PX4 SIH: sphere error 0.104 / 0.103 m, Thomson ratio 1.004 / 1.010, centroid offset
  0.15 / 0.22 m, orbit error 0.065 / 0.049 m, min separation 1.00 / 0.95 m. px4-sih
  models PX4 SIH's velocity errors as a gust the formation cannot see, and both fly
  anchored setpoints (`[vehicle] anchor`); without the gust the emulated formation was far
  too good (sphere error 0.03 m, Thomson 1.000).
- ArduCopter: sphere error 0.080 / 0.112 m, Thomson 1.003 / 1.007, centroid 0.168 / 0.250
  m, orbit error 0.080 / 0.060 m, min separation 1.017 / 1.006 m. arducopter-sitl shapes
  its velocity as ArduCopter does, jerk- and acceleration-limited; as a dead time of the
  step's 0.5 s it flew 1.20 m, 1.47 and 1.83 m.

paper-2 (the target moves; its 60 s are the whole flight, gathering included):

- PX4 SIH: sphere error 0.152 / 0.152 m, Thomson 1.031 / 1.032, centroid 0.32 / 0.31 m,
  orbit error 0.066 / 0.063 m, min separation 1.03 / 0.95 m.
- ArduCopter: sphere error 0.250 / 0.261 m, Thomson 1.057 / 1.049, centroid 0.42 / 0.45 m,
  orbit error 0.057 / 0.067 m, min separation 0.92 / 1.00 m.

The minimum separation is one extreme of a whole flight and varies most between runs (PX4
SIH paper-1 0.84 to 1.14 m over five flights). On ArduCopter's paper-1 it is the pair
that crosses while the formation gathers (4 s in, both near 4 m/s): SITL 1.00 to 1.11 m,
its mission on the emulator 0.74 to 0.97 m (four flights of one SITL flight's mission:
0.97, 0.81, 0.82, 0.83; 0.74 in a full CI run), the emulator's profile closing the pair
faster. Both stay above the envelope's separation (paper-1: 0.5 m), asserted on its own.
The formation's closest pair over the last window is not compared: the Thomson ratio says
how well the drones spread, and that extreme moved by 0.19 m between two PX4 SIH flights
and their emulated ones (SITL / emulator 2.61 / 2.54 m, then 2.65 / 2.46 m; ArduCopter
3.19 / 3.16 m).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.sitl.conftest import DURATION, SitlFlight
from tests.sitl.support import ON_SITL_WORKER, fly_up
from vehicle_link.mission.loader import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900), ON_SITL_WORKER]

#: scenario -> metric -> the largest |SITL - emulator| allowed. paper-1: about twice the
#: largest difference measured above (the minimum separation: its spread, above). paper-2
#: (the whole flight, gathering included) is the heaviest flight of the tier: on PX4 SIH
#: under a full CI run it once flew sphere error
#: 0.251 / 0.154 m, Thomson 1.083 / 1.033, centroid 0.585 / 0.309 m, orbit error 0.195 /
#: 0.066 m, min separation 0.84 / 0.95 m, its agents' control loop having missed about 2 000
#: deadlines per vehicle (1 400-1 600 in the quiet rerun, which gave 0.158 / 0.156, 1.040 /
#: 1.034, 0.363 / 0.308, 0.093 / 0.068): its bounds hold that flight, with some margin.
BOUNDS = {
    "paper-1": {
        "last_sphere_radius_error_mean": 0.08,
        "last_thomson_energy_ratio_mean": 0.03,
        "last_centroid_offset_mean": 0.25,
        "orbit_radius_error_mean": 0.12,
        "min_separation": 0.4,
    },
    "paper-2": {
        "last_sphere_radius_error_mean": 0.15,
        "last_thomson_energy_ratio_mean": 0.08,
        "last_centroid_offset_mean": 0.4,
        "orbit_radius_error_mean": 0.2,
        "min_separation": 0.3,
    },
}


#: The emulated flights' clock rate: what they measure is what they measure at real time
#: (ArduCopter's profile, paper-1, x1 / x3: sphere error 0.106 / 0.117 m, Thomson 1.006 /
#: 1.007, centroid 0.235 / 0.256 m, orbit error 0.078 / 0.070 m; 111 / 42 s of wall time).
#: x2, not x3: the PX4 flavour's heavier streams at x3 fell behind (a control loop at 44 of
#: 50 Hz, 10 % of the deadlines missed); at x2 none did (paper-1: 70 s of wall time).
EMULATOR_SPEEDUP = 2.0


@pytest.mark.parametrize("scenario", ["paper-1", "paper-2"])
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_the_emulator_flies_the_sitl_mission_as_sitl_does(
    autopilot: str, scenario: str, sitl_flight: SitlFlight, tmp_path: Path
) -> None:
    folder, real = sitl_flight(autopilot, scenario)
    mission = folder / "scenario.toml"
    flown = load_scenario(mission)
    profile = flown.vehicle.profile
    assert profile != "point-mass", "the SITL flight's mission names its fitted profile"
    speedup = ("--speedup", str(EMULATOR_SPEEDUP))
    _, emulated = fly_up(mission, "emulator", tmp_path, DURATION[scenario], autopilot, *speedup)
    assert emulated["vehicles"] == "emulator"
    table = "\n".join(
        f"{key}: SITL {real[key]:.3f}, emulator ({profile}) {emulated[key]:.3f}"
        for key in BOUNDS[scenario]
    )
    table += f"\nfell behind: SITL {real['degraded']}, emulator {emulated['degraded']}"
    print(table)
    for key, bound in BOUNDS[scenario].items():
        assert abs(real[key] - emulated[key]) <= bound, table
    floor = flown.envelope.min_separation
    assert min(real["min_separation"], emulated["min_separation"]) > floor, table
