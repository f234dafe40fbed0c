"""The whole system on real autopilots: `swarm up SCENARIO --vehicles ardupilot-sitl` and
`px4-sitl`, inside a network namespace of the test's own (the SITL ports are fixed), flown
and measured from the flight folder it leaves, the autopilots' own reports:

- every vehicle takes off (ArduCopter: no setpoint cancels its NAV_TAKEOFF) and reaches its
  start position within the staging tolerance, the formation then starts (not by timeout);
- the formation of the last window (gcs.metrics `last_*`) on its sphere, apart, and no two
  vehicles ever closer than the envelope's separation;
- paper-2: the simulated cameras' observations of the moving target, fused by the ground
  station's Kalman filter, track the truth.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path
from typing import Any

import pytest

from gcs.recording import PROCESS_LOG_DIR, SITL_DIR
from tests.procs import swarm
from tests.sitl.support import sitl_binaries, sitl_host
from vehicle_link.mission.loader import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]
#: s flown in formation: paper-1's last 60 s window after the formation has gathered.
DURATION = {"paper-1": 90.0, "paper-2": 60.0}
#: s `swarm up` may take beyond the flight: boot, arming (ArduCopter's EKF takes GPS some
#: 20-40 s after boot), take-off, staging, the stop.
OVERHEAD = 240.0
#: Bounds over the last window, from the autopilots' reports (m), measured with a margin
#: (regression guards; issue 12's target for paper-1 is 0.15 m): sphere error paper-1
#: 0.08 (ArduCopter) and 0.13 m (PX4); paper-2, whose target manoeuvres, 0.21 (PX4) to
#: 0.26 m (ArduCopter; the emulator's point mass: 0.04 m; the radial stiffness fitted to a
#: 0.5 s response is 1 1/s); orbit error paper-1 0.07 m, paper-2 0.06-0.08 m (0.17 m seen
#: on a loaded machine); the estimate's RMS error 0.10-0.33 m.
SPHERE_ERROR_MEAN = {"paper-1": 0.2, "paper-2": 0.4}
ORBIT_ERROR_MEAN = {"paper-1": 0.15, "paper-2": 0.25}
TARGET_RMSE = 0.5


def _fly(autopilot: str, scenario: str, out: Path) -> tuple[Path, dict[str, Any]]:
    """`swarm up` on SITL in a namespace of its own; the flight folder and its metrics."""
    sitl_binaries(autopilot)
    argv = swarm(
        "up", scenario, "--vehicles", f"{autopilot}-sitl", "--out", str(out),
        "--duration", str(DURATION[scenario]),
    )  # fmt: skip
    with sitl_host() as host:
        done = subprocess.run(
            host.exec(argv), capture_output=True, text=True, check=False,
            timeout=DURATION[scenario] + OVERHEAD,
        )  # fmt: skip
    assert done.returncode == 0, f"{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    (folder,) = out.iterdir()
    return folder, json.loads((folder / "metrics.json").read_text())


@pytest.mark.parametrize("scenario", ["paper-1", "paper-2"])
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_formation_on_real_autopilots(autopilot: str, scenario: str, tmp_path: Path) -> None:
    folder, metrics = _fly(autopilot, scenario, tmp_path)
    mission = load_scenario(folder / "scenario.toml")  # the copy with the SITL's response
    logs = folder / PROCESS_LOG_DIR
    agents = (logs / "agents.log").read_text()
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
    if scenario == "paper-2":  # a moving target, seen by the cameras and fused
        assert metrics["target_source"] == "truth"
        assert metrics["target_rmse"] is not None and metrics["target_rmse"] < TARGET_RMSE
