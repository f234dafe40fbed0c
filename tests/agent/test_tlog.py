"""The link's tlog: an agent flying the emulator records every MAVLink message it receives
and sends, in the format pymavlink and MAVProxy read; a log cut mid-record (a killed
process) stays readable up to the cut."""

from __future__ import annotations

import asyncio
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.agent.support import emulated, ground_and_agent_buses
from vehicle_link.agent import Agent, AgentConfig
from vehicle_link.bus import keys
from vehicle_link.bus.schema import VehicleState
from vehicle_link.control import ControlParams
from vehicle_link.mavlink_io import LinkConfig, Tlog, mavlink
from vehicle_link.mission.loader import load_scenario

MISSION = "tlog-test"
SCENARIO = load_scenario("paper-1")
MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"


def _read_tlog(path: Path) -> list[tuple[str, int, float]]:
    """(type, source system, timestamp s) of every message pymavlink reads from a tlog."""
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (msg := log.recv_match()) is not None:
        out.append((msg.get_type(), msg.get_srcSystem(), msg._timestamp))
    log.close()
    return out


async def _fly(tlog: Path, states_wanted: int) -> None:
    """One agent on one emulated PX4 vehicle until it has published `states_wanted` states
    (each control step streams a setpoint first: PX4 takes them on the ground); no formation
    command, so it holds on the ground."""
    states: asyncio.Queue[VehicleState] = asyncio.Queue()
    stop = asyncio.Event()
    async with emulated("px4", 1, SCENARIO) as (_, urls):
        config = AgentConfig(
            vehicle_id=1,
            mission=MISSION,
            link=LinkConfig(urls[0], tlog=tlog),
            origin=SCENARIO.origin,
            control=ControlParams(envelope=SCENARIO.envelope, avoidance=SCENARIO.avoidance),
        )
        async with (
            ground_and_agent_buses() as (watcher, agent_bus),
        ):
            watcher.subscribe(
                keys.vehicle(MISSION, 1, "state"), VehicleState, lambda _k, s: states.put_nowait(s)
            )
            flying = asyncio.create_task(Agent(config, agent_bus).run(stop))
            try:
                async with asyncio.timeout(60):
                    for _ in range(states_wanted):
                        await states.get()
            finally:
                stop.set()
                await flying


@pytest.mark.timeout(120)
def test_an_agents_tlog_reads_back_with_pymavlink_and_mavlogdump(tmp_path: Path) -> None:
    tlog = tmp_path / "vehicle-1.tlog"
    asyncio.run(_fly(tlog, states_wanted=20))
    records = _read_tlog(tlog)
    kinds = {(kind, system) for kind, system, _ in records}
    vehicle, agent = 1, LinkConfig("tcp:127.0.0.1:1").source_system
    assert ("HEARTBEAT", vehicle) in kinds
    assert ("GLOBAL_POSITION_INT", vehicle) in kinds
    assert ("SET_POSITION_TARGET_LOCAL_NED", agent) in kinds
    assert ("COMMAND_LONG", agent) in kinds  # the stream requests
    assert ("HEARTBEAT", agent) in kinds  # the link's own, at 1 Hz
    stamps = [t for _, _, t in records]
    assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
    dump = subprocess.run(
        [sys.executable, str(MAVLOGDUMP), str(tlog)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert dump.returncode == 0, dump.stderr
    printed = dump.stdout.splitlines()
    assert len(printed) == len(records)
    assert any("GLOBAL_POSITION_INT" in line for line in printed)
    assert any("SET_POSITION_TARGET_LOCAL_NED" in line for line in printed)


def test_a_tlog_cut_mid_record_reads_up_to_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "cut.tlog"
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    log = Tlog(path)
    ends = []
    for k in range(6):
        msg = mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, 3, 0, k, 4)
        msg.pack(mav)
        log.write(msg)  # each record reaches the file as it is written
        ends.append(path.stat().st_size)
    log.close()
    data = path.read_bytes()
    assert len(_read_tlog(path)) == 6
    for cut in (ends[3] + 5, ends[3] + 8 + 4, ends[4] - 1):  # in the timestamp, in the message
        cut_path = tmp_path / f"cut-{cut}.tlog"
        cut_path.write_bytes(data[:cut])
        records = _read_tlog(cut_path)
        assert [kind for kind, _, _ in records] == ["HEARTBEAT"] * 4
