"""The agent's MAVLink link and autopilot profiles against the real emulator over loopback
sockets: TCP for the ArduPilot flavour (SERIAL0 layout), UDP for PX4 (offboard layout)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import numpy as np
import pytest

from tests.agent.support import emulated
from vehicle_link.autopilot import PX4, ArduPilot, Autopilot, UnsupportedAutopilotError
from vehicle_link.mavlink_io import RESULT_TIMEOUT, LinkConfig, MavlinkLink, parse_url

pytestmark = pytest.mark.timeout(90)
MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED = 0, 2


@asynccontextmanager
async def flying_link(flavour: str) -> AsyncIterator[tuple[Autopilot, MavlinkLink]]:
    """An emulated vehicle serving on a free port and an agent link connected to it."""
    async with emulated(flavour) as (_, urls), MavlinkLink(LinkConfig(urls[0])) as link:
        heartbeat = await link.wait_autopilot(20.0)
        assert heartbeat is not None, "no autopilot heartbeat"
        yield Autopilot.for_heartbeat(heartbeat)(link), link


async def _stream_until(
    autopilot: Autopilot, v_enu: list[float], kind: str, predicate: object, timeout: float
) -> object:
    """Stream a velocity setpoint at 20 Hz until a message satisfying predicate arrives."""
    link = autopilot.link
    waiter = link.expect(kind, predicate)  # type: ignore[arg-type]

    async def stream() -> None:
        while True:
            autopilot.send_velocity(np.array(v_enu), None)
            await asyncio.sleep(0.05)  # the setpoint rate, not a synchronisation

    streamer = asyncio.create_task(stream())
    try:
        return await link.wait_expected(waiter, timeout)
    finally:
        streamer.cancel()


async def _arm_when_ready(autopilot: Autopilot) -> int:
    """Arming is refused until the position estimate is ready: retry on each SYS_STATUS."""
    for _ in range(20):
        result = await autopilot.arm()
        if result == MAV_RESULT_ACCEPTED:
            return result
        await autopilot.link.wait_message("SYS_STATUS", 2.0)
    return result


async def _fly(flavour: str) -> None:
    async with flying_link(flavour) as (autopilot, link):
        assert isinstance(autopilot, ArduPilot if flavour == "ardupilot" else PX4)
        # GLOBAL_POSITION_INT, LOCAL_POSITION_NED, EXTENDED_SYS_STATE
        results = await autopilot.request_streams({33: 10.0, 32: 10.0, 245: 2.0})
        assert set(results.values()) == {MAV_RESULT_ACCEPTED}
        assert await link.wait_message("GLOBAL_POSITION_INT", 5.0) is not None
        assert await _arm_when_ready(autopilot) == MAV_RESULT_ACCEPTED
        if flavour == "ardupilot":
            assert await autopilot.enter_offboard() == MAV_RESULT_ACCEPTED
            assert await autopilot.takeoff(5.0) == MAV_RESULT_ACCEPTED
            up = await link.wait_message(
                "GLOBAL_POSITION_INT", 30.0, lambda m: m.relative_alt > 4800
            )
        else:
            # PX4 enters OFFBOARD only while setpoints stream: pre-stream, switch, climb
            climb = asyncio.create_task(
                _stream_until(
                    autopilot,
                    [0.0, 0.0, 2.0],
                    "GLOBAL_POSITION_INT",
                    lambda m: m.relative_alt > 4800,
                    30.0,
                )
            )
            await link.wait_message("HEARTBEAT", 2.0)  # > 2 Hz for a while
            assert await autopilot.enter_offboard() == MAV_RESULT_ACCEPTED
            up = await climb
        assert up is not None, "did not climb to 5 m"
        assert autopilot.in_offboard(link.heartbeat)
        # an east velocity in the mission frame moves the vehicle east (NED y)
        moved = await _stream_until(
            autopilot, [1.0, 0.0, 0.0], "LOCAL_POSITION_NED", lambda m: m.y > 1.0, 15.0
        )
        assert moved is not None and abs(moved.x) < 0.3  # type: ignore[attr-defined]
        assert await autopilot.land() == MAV_RESULT_ACCEPTED
        landed = await link.wait_message("EXTENDED_SYS_STATE", 30.0, lambda m: m.landed_state == 1)
        assert landed is not None


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_take_off_fly_east_and_land(flavour: str) -> None:
    asyncio.run(_fly(flavour))


async def _refused_commands_are_reported() -> None:
    async with flying_link("ardupilot") as (autopilot, link):
        assert await autopilot.takeoff(5.0) != MAV_RESULT_ACCEPTED  # disarmed: refused
        link.target_system = 42  # nobody: no ACK, reported as a timeout, never assumed
        assert await link.command(400, 1.0, retries=2, timeout=0.3) == RESULT_TIMEOUT


def test_refused_and_unanswered_commands_are_reported() -> None:
    asyncio.run(_refused_commands_are_reported())


async def _stopped_stream() -> None:
    async with flying_link("px4") as (autopilot, link):
        assert await link.wait_message("ATTITUDE", 5.0) is not None  # the flavour's default
        results = await autopilot.request_streams({30: 0.0, 33: 10.0})
        assert results == {30: MAV_RESULT_ACCEPTED, 33: MAV_RESULT_ACCEPTED}
        count = link.received["ATTITUDE"]
        for _ in range(10):  # 1 s of the position stream, which goes on
            assert await link.wait_message("GLOBAL_POSITION_INT", 2.0) is not None
        assert link.received["ATTITUDE"] <= count + 1  # one may have been on its way


def test_a_stream_asked_at_rate_zero_stops() -> None:
    """Rate 0 stops a message (SET_MESSAGE_INTERVAL -1), as the agent asks of PX4's
    high-rate streams it has no use for (`Autopilot.quieted`)."""
    assert PX4.quieted and all(hz >= 0 for hz in PX4.quieted.values())
    asyncio.run(_stopped_stream())


def test_connection_strings() -> None:
    assert parse_url("udpin:0.0.0.0:14540") == ("udpin:0.0.0.0:14540", None)
    assert parse_url("tcp:127.0.0.1:5760") == ("tcp:127.0.0.1:5760", None)
    assert parse_url("/dev/ttyUSB0,57600") == ("/dev/ttyUSB0", 57600)
    for bad in ("tcp:127.0.0.1", "udpin::14540", "COM3", "tcp:host:99999"):
        with pytest.raises(ValueError, match="mavlink: "):
            parse_url(bad)
    with pytest.raises(UnsupportedAutopilotError, match="one of ardupilot, px4"):
        Autopilot.named("betaflight")


async def _signed(key: bytes | None) -> int:
    secret = bytes(range(32))
    async with (
        emulated("ardupilot", signing_key=secret) as (_, urls),
        MavlinkLink(LinkConfig(urls[0], signing_key=key)) as link,
    ):
        heartbeat = await link.wait_autopilot(20.0)
        assert heartbeat is not None  # the vehicle's own (signed) heartbeats arrive
        if key is None:
            return await link.command(400, 1.0, retries=2, timeout=1.0)
        return await Autopilot.for_heartbeat(heartbeat)(link).arm_when_ready(15.0)


def test_signed_link_commands_and_unsigned_ones_are_refused() -> None:
    """With MAVLink 2 signing required by the vehicle, the agent's signed commands are
    obeyed and an agent without the key gets no answer (reported, never assumed)."""
    assert asyncio.run(_signed(bytes(range(32)))) == MAV_RESULT_ACCEPTED
    assert asyncio.run(_signed(None)) == RESULT_TIMEOUT
