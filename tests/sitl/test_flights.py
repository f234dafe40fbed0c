"""The whole system on real autopilots: `swarm up SCENARIO --vehicles ardupilot-sitl` and
`px4-sitl`, inside a network namespace of the test's own (the SITL ports are fixed), flown
and measured from the flight folder it leaves, the autopilots' own reports:

- every vehicle takes off (ArduCopter: no setpoint cancels its NAV_TAKEOFF) and reaches its
  start position within the staging tolerance, the formation then starts (not by timeout);
- the formation of the last window (gcs.metrics `last_*`) on its sphere, apart, and no two
  vehicles ever closer than the envelope's separation;
- paper-1: issue 12's targets for a formation on real autopilots, over the last 60 s:
  sphere error mean <= 0.15 m, Thomson ratio mean <= 1.02, the drones' mean within 0.3 m
  of the commanded centre, no two closer than 0.5 m;
- paper-2: the simulated cameras' observations of the moving target, fused by the ground
  station's Kalman filter, track the truth;
- paper-4 (an obstacle between the start and the target): the parity suite's end-to-end
  bounds for a mission with obstacles: no vehicle ever inside the obstacle, none closer to
  another than the envelope's separation, and the formation's final Thomson ratio within
  1 % (ArduCopter; PX4 SIH within 5 %).
"""

from __future__ import annotations

import re
from collections import Counter

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.recording import PROCESS_LOG_DIR, SITL_DIR, TLOG_DIR
from tests.sitl.conftest import SitlFlight
from tests.sitl.support import ON_SITL_WORKER
from vehicle_link.autopilot import PX4
from vehicle_link.mission.loader import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600), ON_SITL_WORKER]
#: Bounds over the last window, from the autopilots' reports (m), measured with a margin
#: (regression guards; issue 12's target for paper-1 is 0.15 m): sphere error paper-1
#: 0.08 (ArduCopter) and 0.13 m (PX4); paper-2, whose target manoeuvres, 0.21 (PX4) to
#: 0.26 m (ArduCopter; the emulator's point mass: 0.04 m; the radial stiffness fitted to a
#: 0.5 s response is 1 1/s); orbit error paper-1 0.07 m, paper-2 0.06-0.08 m (0.17 m seen
#: on a loaded machine); the estimate's RMS error 0.10-0.33 m; paper-4 sphere error 0.16
#: (PX4) to 0.21 m (ArduCopter), orbit error 0.06 m.
SPHERE_ERROR_MEAN = {"paper-1": 0.2, "paper-2": 0.4, "paper-4": 0.5}
ORBIT_ERROR_MEAN = {"paper-1": 0.15, "paper-2": 0.25, "paper-4": 0.25}
TARGET_RMSE = 0.5
#: The final Thomson ratio of a mission with obstacles: the parity suite's 1.01 on
#: ArduCopter (measured 1.002-1.003); PX4 SIH meets it only at times (1.016 before anchored
#: setpoints, 1.007 and 1.018 with them: avoidance releases the anchor near the obstacle),
#: held here as a regression guard.
OBSTACLE_THOMSON = {"ardupilot": 1.01, "px4": 1.05}
#: paper-1's formation (issue 12, item 3), measured: ArduCopter sphere error 0.080 m,
#: Thomson ratio 1.003, centroid 0.17 m; PX4 SIH (anchored setpoints) 0.100-0.125 m,
#: 1.004-1.007, 0.14-0.18 m; closest approach in the window 2.6-3.2 m.
FORMATION_TARGETS = {
    "last_sphere_radius_error_mean": 0.15,
    "last_thomson_energy_ratio_mean": 1.02,
    "last_centroid_offset_mean": 0.3,
}


@pytest.mark.parametrize("scenario", ["paper-1", "paper-2", "paper-4"])
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_formation_on_real_autopilots(
    autopilot: str, scenario: str, sitl_flight: SitlFlight
) -> None:
    folder, metrics = sitl_flight(autopilot, scenario)
    mission = load_scenario(folder / "scenario.toml")  # the copy with the SITL's response
    logs = folder / PROCESS_LOG_DIR
    agent_logs = sorted(logs.glob("agents-*.log"))  # one agents process per SITL vehicle
    assert len(agent_logs) == mission.n_vehicles, sorted(logs.iterdir())
    agents = "".join(log.read_text() for log in agent_logs)
    launched = re.findall(r"vehicle (\d+): .*: launched, MAV_RESULT_ACCEPTED", agents)
    assert sorted(map(int, launched)) == list(range(1, mission.n_vehicles + 1)), agents[-3000:]
    assert "did not climb" not in agents
    gcs = (logs / "gcs.log").read_text()
    assert "formation started: every vehicle at its start position" in gcs, gcs[-2000:]
    assert (folder / SITL_DIR / "vehicle-1").is_dir()
    assert metrics["vehicles"] == f"{autopilot}-sitl"
    assert mission.vehicle.response_delay is not None  # the SITL's, fitting the gains
    assert metrics["min_separation"] > mission.envelope.min_separation, metrics
    assert metrics["last_sphere_radius_error_mean"] <= SPHERE_ERROR_MEAN[scenario], metrics
    assert metrics["orbit_radius_error_mean"] <= ORBIT_ERROR_MEAN[scenario], metrics
    if scenario == "paper-1":
        for key, bound in FORMATION_TARGETS.items():
            assert metrics[key] <= bound, (key, metrics)
        assert metrics["last_min_separation"] > 0.5, metrics
    if mission.obstacles:
        assert metrics["min_obstacle_clearance"] > 0, metrics
        assert metrics["thomson_energy_ratio"] <= OBSTACLE_THOMSON[autopilot], metrics
    if scenario == "paper-2":  # a moving target, seen by the cameras and fused
        assert metrics["target_source"] == "truth"
        assert metrics["target_rmse"] is not None and metrics["target_rmse"] < TARGET_RMSE


#: Seconds after the agent asked for its streams when PX4's rates are judged, and how long.
QUIET_AFTER, QUIET_FOR = 2.0, 20.0
SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL


def test_the_agent_quiets_px4_streams_it_does_not_use(sitl_flight: SitlFlight) -> None:
    """PX4's onboard link streams some 440 messages a second, each a parse in the agents'
    process; after its take-over an agent's link carries the ones `PX4.quieted` keeps at
    their rates (measured: 101 messages a second, the position at the control rate)."""
    folder, _ = sitl_flight("px4", "paper-1")
    mission = load_scenario(folder / "scenario.toml")
    asked, counts = None, Counter[str]()
    tlog = mavutil.mavlink_connection(str(folder / TLOG_DIR / "vehicle-1.tlog"))
    while (msg := tlog.recv_match()) is not None:
        kind = msg.get_type()
        if asked is None and kind == "COMMAND_LONG" and msg.command == SET_MESSAGE_INTERVAL:
            asked = msg._timestamp  # the agent's first
        elif msg.get_srcComponent() != mavlink.MAV_COMP_ID_AUTOPILOT1 or asked is None:
            continue
        elif 0 <= msg._timestamp - asked - QUIET_AFTER < QUIET_FOR:
            counts[kind] += 1
    assert asked is not None, "the agent asked for no stream"
    rates = {kind: n / QUIET_FOR for kind, n in counts.items()}
    for msg_id, hz in PX4.quieted.items():
        kind = mavlink.mavlink_map[msg_id].msgname
        assert rates.get(kind, 0.0) <= 1.2 * hz, (kind, rates)
    assert rates["GLOBAL_POSITION_INT"] >= 0.8 * mission.formation.setpoint_rate, rates
    assert sum(rates.values()) < 130.0, rates
