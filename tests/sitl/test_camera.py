"""`swarm camera` on real SITL autopilots (ArduCopter, PX4 SIH): the simulated camera's
tracking reports reach the agent's link through the autopilot's own MAVLink routing.

Everything runs inside a network namespace of the test's own: `swarm sitl` (one vehicle),
`swarm camera` on the vehicle's camera port, and a probe on the agent's port that plays the
agent (system id 250): it arms the vehicle, takes it off to ALTITUDE m above its home and
prints the CAMERA_TRACKING_GEO_STATUS it hears. The mission's target stands under the
vehicle's home, so the nadir camera sees it from the hover.

Before the probe, `swarm doctor` checks the vehicle on the agent's port and leaves, and the
probe arrives only after the autopilot has noticed the ground station's loss (a preflight
and then the agent, as the guide runs them): a silent listener on the agent's port waits
for the autopilot's heartbeat to leave MAV_STATE_STANDBY once the autopilot's own timeout
has run (ArduCopter: CRITICAL, its GCS failsafe; PX4: UNINIT, its preflight checks failing
for the lost GCS; measured 4.5 s and 10.7-12.2 s after the doctor). The loss refuses the
first arming (ArduCopter "Arm: GCS failsafe on", PX4 "Preflight Fail: No connection to the
GCS") and is cleared by the agent's heartbeats; it must not cost the launch.

This module is also the probe process: `python -m tests.sitl.test_camera AGENT_URL
AUTOPILOT`, and the listener: `python -m tests.sitl.test_camera AGENT_URL --listen S`.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicle.sitl import GCS_TIMEOUT
from tests.e2e.faults_support import derived_scenario
from tests.procs import Child, swarm
from tests.sitl.support import (
    AUTOPILOTS,
    free_px4_offset,
    run_in,
    sitl_binaries,
    sitl_host,
    swarm_sitl,
)
from vehicle_link.autopilot import Autopilot
from vehicle_link.flight_log import read_jsonl
from vehicle_link.frames import geodetic_to_enu
from vehicle_link.mavlink_io import MAV_RESULT_ACCEPTED, LinkConfig, MavlinkLink
from vehicle_link.mission.schema import Scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

#: m above home the probe hovers the vehicle at.
ALTITUDE = 10.0
#: m the reported hover may be from ALTITUDE above home.
HOVER_TOL = 3.0
#: Tracking reports the test collects.
REPORTS = 20
#: Seconds the probe gets to arm the vehicle and climb (SITL's estimate converges first).
FLY_TIMEOUT = 150.0
#: Seconds the listener waits for the autopilot to report the lost ground station.
LOSS_TIMEOUT = 60.0
#: Seconds without a ground station after which each autopilot reports its loss
#: (ArduCopter FS_GCS_TIMEOUT as `swarm sitl` sets it; PX4 COM_DL_LOSS_T, its default).
LOST_AFTER = {"ardupilot": GCS_TIMEOUT, "px4": 10.0}
#: What each autopilot says when the agent's heartbeats end the gap's failsafe (measured:
#: ArduCopter first refuses "Arm: GCS failsafe on", PX4 "Preflight Fail: No connection to
#: the GCS").
GAP_CLEARED = {"ardupilot": "GCS Failsafe Cleared", "px4": "GCS connection regained"}


def _mission(folder: Path) -> tuple[Path, Scenario]:
    """paper-1 with its first vehicle only and the target still at that vehicle's start."""

    def edit(d: dict[str, Any]) -> None:
        d["vehicles"] = d["vehicles"][:1]
        d["targets"] = [{"position": d["vehicles"][0]["position"][:2], "velocity": [0.0, 0.0]}]

    return derived_scenario(folder, "camera-sitl", edit)


def _reports(probe: Child, count: int, timeout: float) -> list[dict[str, Any]]:
    """The first `count` tracking reports the probe printed, within timeout s."""

    def reports() -> list[str]:
        return [line for line in probe.stdout if line.startswith("{")]

    probe.wait_for(lambda _: len(reports()) >= count, timeout)
    return [json.loads(line) for line in reports()[:count]]


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_camera_reports_reach_the_agent_link(autopilot: str, tmp_path: Path) -> None:
    sitl_binaries(autopilot)
    path, scenario = _mission(tmp_path)
    shift = ("--instance-offset", str(free_px4_offset(1) if autopilot == "px4" else 0))
    truth = tmp_path / "truth.jsonl"
    camera_argv = swarm(
        "camera", "--mission", str(path), "--autopilot", autopilot, "--seed", "3",
        "--truth-log", str(truth), "--targets-wait-signal", *shift,
    )  # fmt: skip
    with (
        sitl_host() as host,
        swarm_sitl(host, str(path), autopilot, tmp_path / "sitl", *shift) as fleet,
    ):
        (vehicle,) = fleet.vehicles
        doctor_argv = swarm(
            "doctor", "--mission", str(path), "--mavlink", vehicle.agent_url, "--id", "1",
            "--json",
        )  # fmt: skip
        doctor = subprocess.run(
            host.exec(doctor_argv), capture_output=True, text=True, timeout=120, check=False
        )
        rows = {r["check"]: r for r in json.loads(doctor.stdout)["checks"] if r["vehicle"] == 1}
        assert rows["heartbeat"]["status"] == "pass", doctor.stdout
        listener = [
            sys.executable, "-m", "tests.sitl.test_camera", vehicle.agent_url,
            "--listen", str(LOST_AFTER[autopilot]),
        ]  # fmt: skip
        with run_in(host, listener) as (listen,):
            listen.wait_for_match("^ground station lost", LOSS_TIMEOUT)
        probe_argv = [sys.executable, "-m", "tests.sitl.test_camera", vehicle.agent_url, autopilot]
        with run_in(host, camera_argv) as (camera,), run_in(host, probe_argv) as (probe,):
            camera.wait_for_match(f"camera 1: linked on {vehicle.camera_url}$", 60, "stderr")
            probe.wait_for_match("^airborne", FLY_TIMEOUT)
            texts = [line for line in probe.stdout if line.startswith("text: ")]
            print("\n".join(texts))
            # the gap raised the autopilot's ground-station loss, which refused arming until
            # the agent's heartbeats cleared it
            assert any(GAP_CLEARED[autopilot] in line for line in texts), texts
            reports = _reports(probe, REPORTS, timeout=30)
            camera.popen.send_signal(signal.SIGUSR1)
            camera.wait_for_match("targets start at t = ", 10, "stderr")
            camera.stop()
            camera.reap()
            assert camera.returncode == 0, camera.tail()
            assert any(line.startswith("stopped (") for line in camera.stdout), camera.stdout

    assert {tuple(r["src"]) for r in reports} == {(1, 100)}  # the vehicle's camera component
    target = np.array([*scenario.targets[0].position, scenario.terrain_height])
    enu = np.array(
        [geodetic_to_enu(r["lat"], r["lon"], r["alt"], scenario.origin) for r in reports]
    )
    dist = np.array([r["dist"] for r in reports])
    sigma = np.array([r["h_acc"] for r in reports])
    # the range from the end of the climb (PX4's altitude above sea level trails the
    # relative altitude the probe waits on by a metre or so)
    np.testing.assert_allclose(dist, ALTITUDE, atol=HOVER_TOL)
    np.testing.assert_allclose(sigma, 0.3 + 0.02 * dist, rtol=1e-5)  # the default camera
    np.testing.assert_allclose(enu[:, 2], target[2], atol=0.01)
    err = enu[:, :2] - target[:2]
    assert np.all(np.abs(err) < 5 * sigma[:, None]), err
    assert np.all(np.abs(err.mean(axis=0)) < 4 * sigma.mean() / np.sqrt(len(err))), err

    lines, skipped = read_jsonl(truth)
    assert skipped == 0 and lines[0]["log"] == "truth" and lines[0]["vehicle_source"] == "reported"
    frames = [line for line in lines if "targets" in line]
    assert len(frames) > 10
    np.testing.assert_allclose(frames[-1]["targets"], [target])
    np.testing.assert_allclose(frames[-1]["vehicles"][0], [*target[:2], ALTITUDE], atol=HOVER_TOL)
    starts = [line for line in lines if line.get("event") == "targets-start"]
    assert len(starts) == 1 and starts[0]["t"] > frames[0]["t"]


# --- the probe process -------------------------------------------------------------------
async def _probe(agent_url: str, autopilot: str) -> int:
    """Arm, take off to ALTITUDE, print "airborne", then one JSON line per tracking report
    (lat, lon deg; alt m AMSL; h_acc, dist m; src [sysid, compid]) until SIGINT; every
    STATUSTEXT as a line "text: TEXT"."""
    stop = asyncio.Event()
    asyncio.get_running_loop().add_signal_handler(signal.SIGINT, stop.set)
    link = MavlinkLink(LinkConfig(agent_url))  # the agent's system id
    # before the link's first heartbeat, which clears the lost ground station at once
    link.subscribe("STATUSTEXT", lambda m: print(f"text: {m.text.rstrip(chr(0))}", flush=True))
    async with link:
        if await link.wait_autopilot(FLY_TIMEOUT) is None:
            print("error: no autopilot heartbeat", flush=True)
            return 1
        profile = Autopilot.named(autopilot)(link)
        await profile.request_streams({33: 10.0, 1: 2.0})  # GLOBAL_POSITION_INT, SYS_STATUS
        result = await profile.arm_when_ready(FLY_TIMEOUT)
        if result == MAV_RESULT_ACCEPTED:
            result = await profile.takeoff(ALTITUDE)
        if result != MAV_RESULT_ACCEPTED:
            print(f"error: arm or take-off: MAV_RESULT {result}", flush=True)
            return 1
        high = await link.wait_message(
            "GLOBAL_POSITION_INT", FLY_TIMEOUT, lambda m: m.relative_alt >= 950 * ALTITUDE
        )
        if high is None:
            print("error: no climb", flush=True)
            return 1
        print("airborne", flush=True)

        def report(msg: Any) -> None:
            line = {
                "lat": msg.lat * 1e-7, "lon": msg.lon * 1e-7, "alt": msg.alt,
                "h_acc": msg.h_acc, "dist": msg.dist,
                "src": [msg.get_srcSystem(), msg.get_srcComponent()],
            }  # fmt: skip
            print(json.dumps(line), flush=True)

        link.subscribe("CAMERA_TRACKING_GEO_STATUS", report)
        await stop.wait()
    return 0


def _listen(agent_url: str, after: float) -> int:
    """Print "ground station lost: STATE" at the first heartbeat of the autopilot, heard
    without a word said (no heartbeat of ours), out of MAV_STATE_STANDBY once its timeout
    for a lost ground station (`after` s) has run from the start (before it PX4's preflight
    checks may fail for other reasons, e.g. a heading estimate not yet stable); then wait
    for SIGINT."""
    link = mavutil.mavlink_connection(
        agent_url, source_system=LinkConfig(agent_url).source_system, dialect="ardupilotmega"
    )
    start = time.monotonic()
    try:
        while True:
            beat = link.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if beat is None or beat.get_srcComponent() != mavlink.MAV_COMP_ID_AUTOPILOT1:
                continue
            if beat.system_status != mavlink.MAV_STATE_STANDBY and time.monotonic() - start > after:
                state = mavlink.enums["MAV_STATE"][beat.system_status].name
                print(f"ground station lost: {state}", flush=True)
                signal.pause()
    except KeyboardInterrupt:
        return 0
    finally:
        link.close()


if __name__ == "__main__":
    p = argparse.ArgumentParser(description="fly a SITL vehicle up, print its camera reports")
    p.add_argument("agent", help="the agent's connection string")
    p.add_argument("autopilot", nargs="?", choices=("ardupilot", "px4"))
    p.add_argument("--listen", type=float, metavar="S", help="only wait for the loss, S s on")
    args = p.parse_args()
    if args.listen is not None:
        sys.exit(_listen(args.agent, args.listen))
    if args.autopilot is None:
        p.error("the autopilot is required to fly")
    sys.exit(asyncio.run(_probe(args.agent, args.autopilot)))
