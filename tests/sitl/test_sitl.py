"""The SITL launcher: `SitlFleet` on stand-in processes (ready, stopped, killed, an exit on
its own reported), then `swarm sitl` on real SITL builds: two ArduCopter and two PX4 SIH
instances of paper-1, each inside a network namespace of the test's own, checked by a
MAVLink probe per vehicle (tests/sitl/probe.py) run in the same namespace: the HEARTBEAT of
system id i + 1 and the right autopilot, the mission's parameters read back,
GLOBAL_POSITION_INT at the vehicle's own start position, a camera component's message heard
on the agent's port, and arming accepted (then disarmed) with no RC and no ground station
but the probe."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicle.sitl import (
    SitlBinaries,
    SitlFleet,
    SitlInstance,
    SitlOptions,
    mission_params,
    plan,
    px4_instance_free,
)
from tests.netns import Host
from tests.procs import Child, processes
from tests.sitl.support import (
    AUTOPILOTS,
    free_px4_offset,
    sitl_binaries,
    sitl_host,
    swarm_sitl,
)
from vehicle_link.frames import enu_to_geodetic
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mission.loader import load_scenario
from vehicle_link.processes import ChildFailedError

pytestmark = pytest.mark.timeout(180)

MISSION = "paper-1"
COUNT = 2
AUTOPILOT_TYPE = {
    "ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    "px4": mavlink.MAV_AUTOPILOT_PX4,
}
#: Parameters read back, per autopilot.
READ_BACK = {
    "ardupilot": ("GUID_TIMEOUT", "MAV_GCS_SYSID", "FS_GCS_ENABLE"),
    "px4": ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RC_IN_MODE", "MPC_XY_VEL_P_ACC"),
}
#: Simulated clock rate: ArduCopter reaches a position and arms in about 12 s of its own
#: time; PX4 SIH in about 4 s.
SPEEDUP = {"ardupilot": 3.0, "px4": 1.0}
#: Seconds (wall) each probe gets, and m from the start position a position may be.
PROBE_TIMEOUT = 60.0
HOME_TOLERANCE = 3.0


def _stand_ins(tmp_path: Path, *scripts: str) -> list[SitlInstance]:
    """ArduPilot instances of the mission whose process is `sh -c SCRIPT` instead."""
    build = SitlBinaries("ardupilot", Path("arducopter"), defaults=Path("copter.parm"))
    options = SitlOptions("ardupilot", count=len(scripts), workdir=tmp_path)
    instances = plan(load_scenario(MISSION), options, build, os.environ)
    return [
        dataclasses.replace(i, argv=("sh", "-c", script))
        for i, script in zip(instances, scripts, strict=True)
    ]


LISTEN = "echo Waiting for connection ....; "


def test_fleet_waits_until_every_instance_listens_then_stops_them(tmp_path: Path) -> None:
    a, b = _stand_ins(tmp_path, LISTEN + "exec sleep 60", "sleep 0.3; " + LISTEN + "exec sleep 60")

    async def run() -> SitlFleet:
        async with SitlFleet([a, b]) as fleet:
            await fleet.wait_ready(10)
        return fleet

    fleet = asyncio.run(run())
    assert [c.proc.returncode for c in fleet.children] == [-2, -2]  # SIGINT
    assert fleet.failure is None
    assert (a.cwd / "extra.parm").is_file()
    assert a.log.read_text().startswith("Waiting for connection")


def test_fleet_kills_an_instance_that_ignores_sigint(tmp_path: Path) -> None:
    (a,) = _stand_ins(tmp_path, "trap '' INT; " + LISTEN + "exec sleep 60")

    async def run() -> SitlFleet:
        async with SitlFleet([a], stop_timeout=0.5) as fleet:
            await fleet.wait_ready(10)
        return fleet

    assert asyncio.run(run()).children[0].proc.returncode == -9


def test_fleet_reports_an_instance_that_exits_with_its_last_lines(tmp_path: Path) -> None:
    a, b = _stand_ins(tmp_path, LISTEN + "exec sleep 60", "echo bad parameter file; exit 3")

    async def run() -> None:
        async with SitlFleet([a, b]) as fleet:
            await fleet.wait_ready(10)

    with pytest.raises(ChildFailedError) as failed:
        asyncio.run(run())
    message = str(failed.value)
    assert message.startswith("vehicle-2 (ardupilot SITL) exited with status 3; last lines of ")
    assert message.endswith("\n  bad parameter file")


def test_fleet_ready_wait_times_out_naming_the_instance(tmp_path: Path) -> None:
    (a,) = _stand_ins(tmp_path, "exec sleep 60")

    async def run() -> None:
        async with SitlFleet([a]) as fleet:
            await fleet.wait_ready(0.5)

    with pytest.raises(TimeoutError, match=r"^vehicle-1: not listening within 0.5 s$"):
        asyncio.run(run())


def _homes() -> np.ndarray:
    """(COUNT, 3) lat, lon, alt of the mission's first vehicles on the ground."""
    s = load_scenario(MISSION)
    enu = np.array([[*v.position[:2], s.terrain_height] for v in s.vehicles[:COUNT]])
    return np.stack(enu_to_geodetic(enu, s.origin), axis=1)


def _probe(host: Host, autopilot: str, vehicle: Any) -> list[str]:
    lat, lon, alt = vehicle.home
    return host.exec(
        [
            sys.executable, "-m", "tests.sitl.probe", "--agent", vehicle.agent_url,
            "--camera", vehicle.camera_url, "--sysid", str(vehicle.sysid),
            "--autopilot", autopilot, f"--home={lat},{lon},{alt}",
            "--tolerance", str(HOME_TOLERANCE), "--timeout", str(PROBE_TIMEOUT), "--arm",
            *(f"--param={name}" for name in READ_BACK[autopilot]),
        ]
    )  # fmt: skip


def _events(probe: Child) -> dict[str, Any]:
    """The probe's findings by event (params by name) once it is done."""
    probe.wait_for_match(r'"event": "(done|error)"', PROBE_TIMEOUT + 10)
    lines = [json.loads(line) for line in probe.stdout if line.startswith("{")]
    events: dict[str, Any] = {e["event"]: e for e in lines}
    assert "error" not in events, f"{events['error']['what']}\n{probe.tail()}"
    events["param"] = {e["name"]: e["value"] for e in lines if e["event"] == "param"}
    return events


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_swarm_sitl_starts_the_mission_on_real_autopilots(autopilot: str, tmp_path: Path) -> None:
    sitl_binaries(autopilot)
    speedup = SPEEDUP[autopilot]
    offset = free_px4_offset(COUNT) if autopilot == "px4" else 0
    options = ("--count", str(COUNT), "--speedup", str(speedup), "--instance-offset", str(offset))
    template, base, stride = LAYOUTS[autopilot]
    homes = _homes()
    with (
        sitl_host() as host,
        swarm_sitl(host, MISSION, autopilot, tmp_path, *options) as fleet,
    ):
        vehicles = fleet.vehicles
        if autopilot == "px4":  # the instances are taken now, machine-wide
            assert not any(px4_instance_free(offset + k) for k in range(COUNT))
        assert [v.vehicle_id for v in vehicles] == [1, 2]
        assert [v.sysid for v in vehicles] == [1, 2]
        assert [v.agent_url for v in vehicles] == [
            template.format(port=base + stride * (offset + k)) for k in range(COUNT)
        ]
        printed = np.array([v.home for v in vehicles])
        np.testing.assert_allclose(printed[:, :2], homes[:, :2], atol=1e-7)  # deg: 1 cm
        np.testing.assert_allclose(printed[:, 2], homes[:, 2], atol=0.01)
        with processes(*(_probe(host, autopilot, v) for v in vehicles)) as probes:
            found = [_events(p) for p in probes]

    params = mission_params(autopilot, speedup)
    for vehicle, events in zip(vehicles, found, strict=True):
        assert events["heartbeat"]["sysid"] == vehicle.sysid
        assert events["heartbeat"]["autopilot"] == AUTOPILOT_TYPE[autopilot]
        assert events["param"] == pytest.approx({n: params[n] for n in READ_BACK[autopilot]})
        assert events["position"]["error_m"] <= HOME_TOLERANCE
        assert "camera" in events
        assert "armed" in events
    print({autopilot: [{k: e[k]["t"] for k in ("heartbeat", "position", "armed")} for e in found]})
    assert (tmp_path / "vehicle-1" / "sitl.log").stat().st_size > 0
