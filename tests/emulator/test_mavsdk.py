"""MAVSDK 4 (native in-process binding) against both flavours over real loopback sockets."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.geofence import FenceType, GeofenceAsync, GeofenceData, Point, Polygon
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from sim_vehicle.emulator import EmulatorConfig
from sim_vehicle.vehicle import VehicleOptions
from tests.emulator.support import running
from tests.netutil import free_port

T = TypeVar("T")
pytestmark = pytest.mark.timeout(120)
#: Simulated seconds per wall second: MAVSDK's 20 Hz offboard stream is 10 Hz simulated.
SPEEDUP = 2.0
#: goto_location (DO_REPOSITION): m north of home, m above it.
GOTO_NORTH, GOTO_HEIGHT = 10.0, 8.0
#: The geofence polygon's corners (deg off home).
FENCE_CORNERS = ((5e-4, 5e-4), (5e-4, -5e-4), (-5e-4, -5e-4), (-5e-4, 5e-4))


async def first(stream: AsyncIterator[T], cond: Callable[[T], bool], timeout: float = 30) -> T:
    """The first item of a telemetry stream that satisfies cond (bounded in time)."""

    async def scan() -> T:
        async for item in stream:
            if cond(item):
                return item
        raise AssertionError("stream ended")

    try:
        return await asyncio.wait_for(scan(), timeout)
    finally:
        await stream.aclose()  # type: ignore[attr-defined]


async def fly(url: str, expect_sysid: int, ardupilot: bool) -> dict[str, Any]:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=20.0)
        assert system is not None
        assert await system.get_system_id() == expect_sysid
        telemetry, action, offboard = (
            TelemetryAsync(system),
            ActionAsync(system),
            OffboardAsync(system),
        )
        if ardupilot:  # ArduPilot streams nothing until asked (SR0_* are 0)
            for name in ("position", "battery", "landed_state", "position_velocity_ned", "home"):
                await getattr(telemetry, f"set_rate_{name}")(10.0)
            await ParamAsync(system).set_param_int("SR0_EXT_STAT", 2)  # SYS_STATUS: health
        await first(
            telemetry.subscribe_health(), lambda h: h.is_global_position_ok and h.is_armable
        )
        home = await first(telemetry.subscribe_position(), lambda p: abs(p.latitude_deg) > 1)
        battery = await first(telemetry.subscribe_battery(), lambda b: b.remaining_percent > 0)
        plans = await _plans(system, home.latitude_deg, home.longitude_deg)
        await action.set_takeoff_altitude(5.0)
        await action.arm()
        await first(telemetry.subscribe_armed(), bool)
        await action.takeoff()
        await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 4.5)
        start = await first(telemetry.subscribe_position_velocity_ned(), lambda _: True)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 0.0))  # east 2 m/s
        for attempt in range(3):  # PX4 refuses OFFBOARD until the setpoints stream (> 2 Hz)
            try:
                await offboard.start()
                break
            except OffboardError:
                if attempt == 2:
                    raise
                # MAVSDK keeps streaming; try again a few telemetry updates later
                for _ in range(5):
                    await first(telemetry.subscribe_position_velocity_ned(), lambda _: True)
        moved = await first(
            telemetry.subscribe_position_velocity_ned(),
            lambda pv: pv.position.east_m > start.position.east_m + 3.0,
        )
        await offboard.stop()
        north = home.latitude_deg + GOTO_NORTH / 111_320.0  # deg per m of latitude
        await action.goto_location(
            north, home.longitude_deg, home.absolute_altitude_m + GOTO_HEIGHT, 0.0
        )
        there = await first(
            telemetry.subscribe_position(),
            lambda p: (
                abs(p.latitude_deg - north) * 111_320.0 < 1.0
                and abs(p.relative_altitude_m - GOTO_HEIGHT) < 0.5
            ),
        )
        await action.land()
        await first(telemetry.subscribe_landed_state(), lambda s: s.name == "ON_GROUND", timeout=60)
        await first(telemetry.subscribe_armed(), lambda a: not a, timeout=30)
        return {"home": home, "battery": battery, "start": start, "moved": moved,
                "there": there, **plans}  # fmt: skip


async def _plans(system: Any, lat: float, lon: float) -> dict[str, Any]:
    """A mission and a geofence uploaded and downloaded again by MAVSDK (on the ground)."""
    mission = MissionRawAsync(system)
    sent = [
        MissionItem(seq=k, frame=6, command=16, current=int(k == 0), autocontinue=1,
                    param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                    x=round((lat + 1e-4 * k) * 1e7), y=round(lon * 1e7), z=10.0 + k,
                    mission_type=0)
        for k in range(3)
    ]  # fmt: skip
    await mission.upload_mission(sent)
    mission_back = await mission.download_mission()
    fence = GeofenceAsync(system)
    corners = [Point(lat + dlat, lon + dlon) for dlat, dlon in FENCE_CORNERS]
    await fence.upload_geofence(GeofenceData([Polygon(corners, FenceType.INCLUSION)], []))
    fence_back = await fence.download_geofence()
    await mission.clear_mission()
    cleared = await mission.download_mission()
    return {"sent": sent, "mission": mission_back, "fence": fence_back, "corners": corners,
            "cleared": cleared}  # fmt: skip


def _check(result: dict[str, Any]) -> None:
    start, moved = result["start"], result["moved"]
    assert moved.velocity.east_m_s > 1.5
    assert abs(moved.position.north_m - start.position.north_m) < 0.5
    assert 0 < result["battery"].remaining_percent <= 100
    sent, back = result["sent"], result["mission"]
    assert len(back) == len(sent)
    assert [(b.x, b.y, b.z) for b in back[1:]] == [(s.x, s.y, s.z) for s in sent[1:]]
    (polygon,) = result["fence"].polygons
    assert [(round(p.latitude_deg, 7), round(p.longitude_deg, 7)) for p in polygon.points] == [
        (round(c.latitude_deg, 7), round(c.longitude_deg, 7)) for c in result["corners"]
    ]


def test_mavsdk_px4() -> None:
    port = free_port(socket.SOCK_DGRAM)
    config = EmulatorConfig(
        count=1, flavour="px4", base_port=port, px4_local_base=0, speedup=SPEEDUP,
        vehicle=VehicleOptions(ready_delay=1.0),
    )  # fmt: skip
    with running(config) as em:
        result = asyncio.run(fly(f"udpin://127.0.0.1:{port}", 1, ardupilot=False))
        assert em.vehicles[0].mode_name in ("AUTO.LAND", "AUTO.LOITER")
    _check(result)


def test_mavsdk_ardupilot() -> None:
    config = EmulatorConfig(
        count=1, base_port=0, speedup=SPEEDUP, vehicle=VehicleOptions(ready_delay=1.0)
    )
    with running(config) as em:
        host, port = em.endpoints[0].address
        result = asyncio.run(fly(f"tcpout://{host}:{port}", 1, ardupilot=True))
    _check(result)
