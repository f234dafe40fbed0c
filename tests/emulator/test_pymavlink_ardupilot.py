"""The ArduPilot-flavour sequence with a real pymavlink client over TCP loopback."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink import mavutil

from sim_vehicle.emulator import Emulator, EmulatorConfig
from sim_vehicle.vehicle import VehicleOptions
from tests.emulator.support import running

GCS_SYS, GCS_COMP = 255, 190
SPEEDUP = 4.0
pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def emulator() -> Iterator[Emulator]:
    config = EmulatorConfig(
        count=2, base_port=0, speedup=SPEEDUP, vehicle=VehicleOptions(ready_delay=1.0)
    )
    with running(config) as em:
        yield em


def connect(em: Emulator, i: int) -> Any:
    host, port = em.endpoints[i].address
    conn = mavutil.mavlink_connection(
        f"tcp:{host}:{port}", source_system=GCS_SYS, source_component=GCS_COMP, autoreconnect=False
    )
    assert conn.wait_heartbeat(timeout=10) is not None
    return conn


def wait(conn: Any, kind: str | list[str], cond: Any = None, timeout: float = 20.0) -> Any:
    """The first message of kind satisfying cond, or fail after timeout (wall s)."""
    import time

    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        msg = conn.recv_match(type=kind, blocking=True, timeout=left)
        if msg is not None and (cond is None or cond(msg)):
            return msg
    pytest.fail(f"no {kind} matching in {timeout} s")


def command(conn: Any, sysid: int, cmd: int, *params: float) -> int:
    p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
    conn.mav.command_long_send(sysid, 1, cmd, 0, *p)
    ack = wait(conn, "COMMAND_ACK", lambda m: m.command == cmd)
    assert (ack.target_system, ack.target_component) == (GCS_SYS, GCS_COMP)
    return int(ack.result)


def velocity(conn: Any, sysid: int, north: float, east: float, down: float) -> None:
    mask = 0b110111000111  # ignore position, acceleration, yaw, yaw rate
    conn.mav.set_position_target_local_ned_send(
        0, sysid, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, north, east, down,
        0, 0, 0, 0, 0,
    )  # fmt: skip


def test_ardupilot_sequence(emulator: Emulator) -> None:
    m = mavutil.mavlink
    conn = connect(emulator, 0)
    try:
        hb = wait(conn, "HEARTBEAT")
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert hb.autopilot == m.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == m.MAV_TYPE_QUADROTOR
        assert hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == 0
        # Nothing but HEARTBEAT until streams are requested.
        seen = set()
        for _ in range(2):
            seen.add(wait(conn, ["HEARTBEAT", "GLOBAL_POSITION_INT", "SYS_STATUS"]).get_type())
        assert seen == {"HEARTBEAT"}

        conn.mav.request_data_stream_send(1, 1, m.MAV_DATA_STREAM_ALL, 10, 1)
        wait(conn, "GPS_RAW_INT", lambda g: g.fix_type == 3)  # position estimate ready
        assert command(conn, 1, m.MAV_CMD_DO_SET_MODE, 1, 4) == m.MAV_RESULT_ACCEPTED
        wait(conn, "HEARTBEAT", lambda h: h.custom_mode == 4)
        assert command(conn, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == 4  # disarmed
        assert command(conn, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
        wait(conn, "HEARTBEAT", lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
        assert command(conn, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == 0
        wait(conn, "GLOBAL_POSITION_INT", lambda g: g.relative_alt > 4800, timeout=30)
        wait(conn, "EXTENDED_SYS_STATE", lambda s: s.landed_state == m.MAV_LANDED_STATE_IN_AIR)

        # Fly north at 2 m/s for 2 simulated seconds.
        start = wait(conn, "LOCAL_POSITION_NED")
        last_sent_ms = start.time_boot_ms
        while True:
            velocity(conn, 1, 2.0, 0.0, 0.0)
            pos = wait(conn, "LOCAL_POSITION_NED")
            if pos.time_boot_ms - start.time_boot_ms > 2000:
                break
            last_sent_ms = pos.time_boot_ms
        assert pos.vx > 1.8 and abs(pos.vy) < 0.1 and pos.x > start.x + 2.0
        target = wait(conn, "POSITION_TARGET_LOCAL_NED")
        assert target.vx == pytest.approx(2.0) and target.type_mask & 0b111 == 0b111
        # No more setpoints: keeps going until GUID_TIMEOUT = 3 s, then brakes to a stop.
        moving = wait(conn, "LOCAL_POSITION_NED", lambda p: p.time_boot_ms > last_sent_ms + 2700)
        assert moving.vx > 1.8
        stopped = wait(conn, "LOCAL_POSITION_NED", lambda p: abs(p.vx) < 0.05, timeout=20)
        assert last_sent_ms + 3000 < stopped.time_boot_ms < last_sent_ms + 5000

        assert command(conn, 1, m.MAV_CMD_NAV_LAND) == m.MAV_RESULT_ACCEPTED
        wait(conn, "HEARTBEAT", lambda h: h.custom_mode == 9)
        wait(conn, "HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, 60)
        grounded = wait(conn, "GLOBAL_POSITION_INT")
        assert abs(grounded.relative_alt) < 100
        # The other vehicle never moved.
        assert emulator.fleet.p[1, 2] == emulator.fleet.ground
    finally:
        conn.close()
