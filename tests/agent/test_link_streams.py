"""Stream requests against old firmware: an emulated ArduPilot that answers
SET_MESSAGE_INTERVAL with UNSUPPORTED, over a loopback TCP link. The agent falls back to
REQUEST_DATA_STREAM, group by group, and the telemetry comes at the rates asked for."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.cli import build_parser
from sim_vehicle.emulate_command import config_from_args
from sim_vehicle.emulator import Emulator, EmulatorConfig
from sim_vehicle.vehicle import VehicleOptions
from tests.agent.support import Serving
from tests.netutil import free_port
from vehicle_link.autopilot import Autopilot
from vehicle_link.mavlink_io import LinkConfig, MavlinkLink, Message

pytestmark = pytest.mark.timeout(60)
GLOBAL_POSITION_INT, SYS_STATUS, ATTITUDE, VFR_HUD = 33, 1, 30, 74
RATES = {GLOBAL_POSITION_INT: 10.0, SYS_STATUS: 2.0}  # Hz
#: Messages timed per kind: about 3 s of each at its rate.
COUNTS = {"GLOBAL_POSITION_INT": 31, "SYS_STATUS": 7}


@asynccontextmanager
async def old_firmware() -> AsyncIterator[tuple[Emulator, str]]:
    """An emulated ArduPilot without SET_MESSAGE_INTERVAL, and its connection string."""
    port = free_port()
    options = VehicleOptions(ready_delay=1.0, refuse_message_interval=True)
    fleet = Serving(EmulatorConfig(base_port=port, vehicle=options))
    await fleet.start()
    try:
        yield fleet.emulator, f"tcp:127.0.0.1:{port}"
    finally:
        await fleet.stop()


async def _rates(link: MavlinkLink, counts: dict[str, int], timeout: float) -> dict[str, float]:
    """The measured rate (Hz) of each kind: (n - 1) / the time between the first and the
    n-th arrival from now on."""
    times: dict[str, list[float]] = {kind: [] for kind in counts}
    done = asyncio.Event()

    def recorder(kind: str) -> Callable[[Message], None]:
        def record(_msg: Message) -> None:
            if len(times[kind]) < counts[kind]:
                times[kind].append(time.monotonic())
            if all(len(times[k]) == counts[k] for k in counts):
                done.set()

        return record

    for kind in counts:
        link.subscribe(kind, recorder(kind))
    await asyncio.wait_for(done.wait(), timeout)
    return {kind: (len(t) - 1) / (t[-1] - t[0]) for kind, t in times.items()}


async def _fall_back() -> dict[str, float]:
    async with old_firmware() as (emulator, url), MavlinkLink(LinkConfig(url)) as link:
        heartbeat = await link.wait_autopilot(20.0)
        assert heartbeat is not None
        results = await Autopilot.for_heartbeat(heartbeat)(link).request_streams(RATES)
        assert results == dict.fromkeys(RATES, mavlink.MAV_RESULT_UNSUPPORTED)
        rates = await _rates(link, COUNTS, 20.0)
        vehicle = emulator.vehicles[0]
        assert vehicle.counters.unsupported == len(RATES)
        # group by group: the POSITION and EXTENDED_STATUS groups, not every stream
        assert ATTITUDE not in vehicle.streams and VFR_HUD not in vehicle.streams
        return rates


def test_old_firmware_gets_request_data_stream_and_the_rates_asked_for() -> None:
    rates = asyncio.run(_fall_back())
    print(f"measured rates: {rates}")
    assert 7.0 < rates["GLOBAL_POSITION_INT"] < 13.0, rates  # asked for 10 Hz
    assert 1.4 < rates["SYS_STATUS"] < 2.6, rates  # asked for 2 Hz


def test_emulate_has_an_old_firmware_option() -> None:
    parse = build_parser().parse_args
    assert config_from_args(parse(["emulate", "--refuse-message-interval"])).vehicle == (
        VehicleOptions(refuse_message_interval=True)
    )
    assert not config_from_args(parse(["emulate"])).vehicle.refuse_message_interval
