"""Test support for the agent tests: an emulated fleet serving on free loopback ports in
the test's own event loop, and the connection strings its vehicles answer on."""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from sim_vehicle.emulator import Emulator, EmulatorConfig
from sim_vehicle.vehicle import VehicleOptions
from tests.netutil import free_port_block
from vehicle_link.command import LAYOUTS
from vehicle_link.mission.schema import Scenario


@asynccontextmanager
async def emulated(
    flavour: str,
    count: int = 1,
    scenario: Scenario | None = None,
    signing_key: bytes | None = None,
) -> AsyncIterator[tuple[Emulator, list[str]]]:
    """`count` vehicles of `flavour` serving until the block ends (the emulator may also be
    closed inside the block); yields the emulator and each vehicle's connection string."""
    template, _, stride = LAYOUTS[flavour]
    kind = socket.SOCK_STREAM if flavour == "ardupilot" else socket.SOCK_DGRAM
    base = free_port_block(count, stride, kind)
    emulator = Emulator(EmulatorConfig(
        count=count, flavour=flavour, base_port=base, px4_local_base=0, scenario=scenario,
        vehicle=VehicleOptions(ready_delay=1.0), signing_key=signing_key,
    ))  # fmt: skip
    await emulator.start()
    stop = asyncio.Event()
    serving = asyncio.create_task(emulator.serve(stop))
    try:
        yield emulator, [template.format(port=base + stride * i) for i in range(count)]
    finally:
        stop.set()
        with contextlib.suppress(Exception):
            await serving
        with contextlib.suppress(Exception):
            await emulator.close()
