"""The emulator answers the mission protocol and DO_REPOSITION as the real autopilots do:
the same ground-station transcript (tests/sitl/mission_probe.py) from one real SITL
vehicle and from one emulated vehicle of that flavour, each in a network namespace of its
own on the same connection string (both at once), must be equal: ArduCopter's home as the
mission's item 0, the requests it makes, its acks, what it gives back, DENIED outside
GUIDED."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.netns import Host
from tests.procs import processes, swarm
from tests.sitl.support import (
    AUTOPILOTS,
    alongside,
    free_px4_offset,
    sitl_binaries,
    sitl_host,
    swarm_sitl,
)
from vehicle_link.layouts import LAYOUTS

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]
MISSION = "paper-1"
#: Seconds the probe gets (ArduCopter's EKF readiness for a reposition among them).
PROBE_TIMEOUT = 150.0


def _transcript(host: Host, url: str, sysid: int) -> dict[str, Any]:
    argv = [sys.executable, "-m", "tests.sitl.mission_probe", url, str(sysid)]
    with processes(host.exec(argv)) as (probe,):
        line = probe.wait_for(lambda s: s.startswith("{"), PROBE_TIMEOUT)
    return dict(json.loads(line))


def _emulated(autopilot: str) -> dict[str, Any]:
    """The transcript of one emulated vehicle of the flavour, where the agents find it."""
    template, base, _ = LAYOUTS[autopilot]
    argv = swarm("emulate", "--scenario", MISSION, "--count", "1", "--flavour", autopilot)
    with sitl_host("emulated") as host, processes(host.exec(argv)) as (emulator,):
        emulator.wait_for_match(r"^emulating", 30)
        return _transcript(host, template.format(port=base), 1)


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_the_emulator_answers_the_mission_protocol_as_sitl(autopilot: str, tmp_path: Path) -> None:
    sitl_binaries(autopilot)
    offset = free_px4_offset(1) if autopilot == "px4" else 0
    options = ("--count", "1", "--instance-offset", str(offset))
    with (
        alongside(lambda: _emulated(autopilot)) as emulating,
        sitl_host() as host,
        swarm_sitl(host, MISSION, autopilot, tmp_path, *options) as fleet,
    ):
        (vehicle,) = fleet.vehicles
        real = _transcript(host, vehicle.agent_url, vehicle.sysid)
    emulated = emulating.result()
    print(json.dumps({"sitl": real, "emulator": emulated}, indent=1))
    assert emulated == real
