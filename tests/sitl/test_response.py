"""The emulator answers the manoeuvres as the SITL it models: `swarm response` flown on one
real SITL vehicle and on one emulated vehicle of that autopilot's flavour with the profile
fitted to it (the mission copy `swarm up --vehicles AUTOPILOT-sitl` flies), each number
the profile is fitted to within its bound of the other (the others are printed, and listed
below with what they measured). The numbers: the take-off, the climb, the drift in hover,
a 3 m/s velocity step, the stop after the last setpoint (distance, time, the autopilot's
action: its mode then), the descent and the landing (`vehicle_link.response`).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import pytest

from sim_vehicle.flavours import FLAVOURS
from sim_vehicle.sitl import SITL_MISSION, mission_params
from tests.procs import swarm
from tests.sitl.support import AUTOPILOTS, run_in, sitl_host, swarm_sitl
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mission.loader import scenario_source, with_defaults

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

#: s a response flight may take: arming a cold ArduCopter (20-40 s), then about 45 s.
RESPONSE_TIMEOUT = 200.0
#: autopilot -> number -> the largest |SITL - emulator| allowed (the numbers the profile and
#: the flavour's parameters are fitted to). Measured on this machine kind, SITL (two
#: flights) / emulator with the profile:
#: ArduCopter: take-off 6.92, 6.95 / 6.76 s; climb 1.87, 1.88 / 2.06 m/s (the take-off
#: accelerates at WPNAV_ACCEL_Z); hover drift 0.03, 0.03 / 0.00 m; step 10 % 0.60, 0.60 /
#: 0.50-0.56 s, 90 % 1.45, 1.44 / 1.40 s; stop distance 5.73, 5.44 / 5.21-5.27 m
#: (GUID_TIMEOUT 1 s on both); descent 0.50 / 0.50 m/s; land to disarmed 13.6, 12.6 / 14.2
#: s; stopped in GUIDED.
#: PX4 SIH: take-off 9.42, 11.71, 10.00 / 9.62 s (its spool-up varies between flights; without the
#: profile's take-off delay and PX4's take-off speed and ramp the emulator took 2.70 s);
#: climb 1.17, 1.07 / 1.05 m/s; step 10 % 0.22, 0.29 / 0.30-0.36 s, 90 % 0.92, 0.94 /
#: 0.90-0.96 s; stop 2.85, 2.26, 2.91 / 2.36 s and 6.58, 5.96, 6.85 / 5.21 m (it keeps the
#: last setpoint for about 1.35 s with COM_OF_LOSS_T 1 s, then brakes at MPC_ACC_HOR,
#: MPC_JERK_AUTO; the emulator brakes after 1.2 s, so short by up to 1.6 m); land to
#: disarmed 15.4, 16.6, 13.4 / 15.9 s, and 18.9 / 14.9 s beside a loaded test suite (PX4's
#: own spread, 13.4-18.9 s, is wider than the bound of 3.5 s it had); stopped in
#: AUTO.LOITER (COM_OBL_RC_ACT 5).
BOUNDS = {
    "ardupilot": {
        "takeoff_s": 1.5,
        "climb_rate": 0.3,
        "hover_drift": 0.3,
        "step_t10": 0.15,
        "step_t90": 0.3,
        "stop_distance": 1.5,
        "descent_rate": 0.15,
        "land_s": 2.5,
    },
    "px4": {
        "takeoff_s": 3.0,
        "climb_rate": 0.3,
        "step_t10": 0.25,
        "step_t90": 0.3,
        "stop_s": 1.0,
        "stop_distance": 2.0,
        "land_s": 4.5,
    },
}
#: What is not predicted yet (printed, not bounded), SITL / emulator:
#: - ArduCopter's stop duration: 4.25, 2.10 / 2.00 s (its brake sometimes ends in a slow
#:   creep).
#: - PX4 SIH's hover drift 1.22, 0.93 / 2.7-3.4 m and descent 0.65, 0.60 / 0.40-0.49 m/s:
#:   px4-sih models PX4's estimator errors as a gust on all three axes, fitted to the
#:   anchored formation; on zero-velocity setpoints without an anchor that gust pushes the
#:   emulated vehicle further than PX4's errors push PX4, up and down too.


def _mission(autopilot: str, folder: Path) -> Path:
    """paper-1 as `swarm up --vehicles AUTOPILOT-sitl` copies it (the fitted profile)."""
    text, _ = scenario_source("paper-1")
    path = folder / "mission.toml"
    path.write_text(with_defaults(text, SITL_MISSION[f"{autopilot}-sitl"]), "utf-8")
    return path


def _boot_params(autopilot: str) -> list[str]:
    """`swarm emulate --param` for the parameters `swarm sitl` sets that the emulator
    models (the setpoint timeouts and actions)."""
    known = FLAVOURS[autopilot].params
    params = mission_params(autopilot, 1.0)
    return [a for k, v in params.items() if k in known for a in ("--param", f"{k}={v:g}")]


def _response(host: Any, mission: Path, url: str) -> dict[str, Any]:
    argv = swarm("response", "--mission", str(mission), "--mavlink", url, "--json")
    done = subprocess.run(
        host.exec(argv), capture_output=True, text=True, check=False, timeout=RESPONSE_TIMEOUT
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return dict(json.loads(done.stdout))


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_the_emulator_answers_the_manoeuvres_as_sitl_does(autopilot: str, tmp_path: Path) -> None:
    mission = _mission(autopilot, tmp_path)
    with (
        sitl_host() as host,
        swarm_sitl(host, str(mission), autopilot, tmp_path / "sitl", "--count", "1") as fleet,
    ):
        real = _response(host, mission, fleet.vehicles[0].agent_url)
    emulate = swarm(
        "emulate", "--scenario", str(mission), "--flavour", autopilot, "--count", "1",
        *_boot_params(autopilot),
    )  # fmt: skip
    with sitl_host() as host, run_in(host, emulate) as (emulator,):
        emulator.wait_for_match(r"^emulating", 30.0)
        template, port, _ = LAYOUTS[autopilot]
        emulated = _response(host, mission, template.format(port=port))
    table = "\n".join(f"{k}: SITL {real[k]}, emulator {emulated[k]}" for k in real)
    print(table)
    assert real["stop_mode"] == emulated["stop_mode"], table
    for key, bound in BOUNDS[autopilot].items():
        assert abs(real[key] - emulated[key]) <= bound, f"{key}\n{table}"
