"""The agent's link over the connection strings other than tcp: and udpin:, against the
real emulator on loopback: `udpout:` to a vehicle's UDP socket (which answers whoever talks
to it, as a udpin endpoint does), and serial `DEVICE,BAUD` on a pseudo-terminal whose other
end is relayed to a vehicle's TCP port."""

from __future__ import annotations

import asyncio
import socket
import termios
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicle.emulator import Emulator, EmulatorConfig
from sim_vehicle.transport import UdpEndpoint
from sim_vehicle.vehicle import VehicleOptions
from tests.agent.support import Serving
from tests.netutil import free_port
from tests.pty_relay import PtyRelay
from vehicle_link.autopilot import Autopilot
from vehicle_link.mavlink_io import MAV_RESULT_ACCEPTED, LinkConfig, MavlinkLink

pytestmark = pytest.mark.timeout(60)
WAIT = 20.0  # s
BAUD = 57600


@asynccontextmanager
async def vehicle(flavour: str) -> AsyncIterator[Emulator]:
    """One emulated vehicle on loopback. PX4: its UDP socket on an ephemeral port, sending
    to a port nobody listens on until someone talks to it."""
    port = free_port(socket.SOCK_DGRAM if flavour == "px4" else socket.SOCK_STREAM)
    fleet = Serving(EmulatorConfig(
        flavour=flavour, base_port=port, px4_local_base=0,
        vehicle=VehicleOptions(ready_delay=1.0),
    ))  # fmt: skip
    await fleet.start()
    try:
        yield fleet.emulator
    finally:
        await fleet.stop()


async def _exchange(link: MavlinkLink, emulator: Emulator) -> None:
    """Heartbeats both ways, streams asked for and delivered, a command obeyed."""
    heartbeat = await link.wait_autopilot(WAIT)
    assert heartbeat is not None, "no autopilot heartbeat"
    autopilot = Autopilot.for_heartbeat(heartbeat)(link)
    assert set((await autopilot.request_streams({33: 10.0})).values()) == {MAV_RESULT_ACCEPTED}
    assert await link.wait_message("GLOBAL_POSITION_INT", WAIT) is not None
    assert await autopilot.arm_when_ready(WAIT) == MAV_RESULT_ACCEPTED
    assert emulator.vehicles[0].armed
    assert emulator.vehicles[0].counters.received >= 3  # our heartbeat and commands
    assert link.received["BAD_DATA"] == 0


async def _udpout() -> None:
    async with vehicle("px4") as emulator:
        endpoint = emulator.endpoints[0]
        assert isinstance(endpoint, UdpEndpoint)
        host, port = endpoint.address
        async with MavlinkLink(LinkConfig(f"udpout:{host}:{port}")) as link:
            await _exchange(link, emulator)
            # it answers the agent, no longer the port it sent to before the agent spoke
            assert endpoint.remote[1] != emulator.config.port


def test_udpout_to_a_vehicle_that_answers_whoever_talks() -> None:
    asyncio.run(_udpout())


async def _serial() -> dict[str, int]:
    async with vehicle("ardupilot") as emulator:
        relay = PtyRelay(emulator.endpoints[0].address[1])
        try:
            async with MavlinkLink(LinkConfig(f"{relay.device},{BAUD}")) as link:
                await _exchange(link, emulator)
                ispeed, ospeed = termios.tcgetattr(relay.terminal)[4:6]
                assert ispeed == ospeed == getattr(termios, f"B{BAUD}")  # a serial line at BAUD
        finally:
            await asyncio.to_thread(relay.close)
        assert not any(thread.is_alive() for thread in relay.threads)
        return relay.relayed


def test_serial_device_and_baud_on_a_pseudo_terminal() -> None:
    relayed = asyncio.run(_serial())
    print(f"relayed bytes: {relayed}")
    assert min(relayed.values()) > 0


def _heartbeat_frame(seq: int) -> bytes:
    """One autopilot HEARTBEAT (system 1, component 1) as on the wire."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=mavlink.MAV_COMP_ID_AUTOPILOT1)
    mav.seq = seq
    msg = mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0
    )
    return bytes(msg.pack(mav))


async def _peer_closes() -> int:
    """A TCP vehicle that says one heartbeat and hangs up, then, to the link that comes
    back, one more: the link's reconnections."""
    connections = 0
    done = asyncio.Event()

    async def serve(_reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        nonlocal connections
        connections += 1
        writer.write(_heartbeat_frame(connections))
        await writer.drain()
        if connections > 1:
            await done.wait()
        writer.close()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    async with server, MavlinkLink(LinkConfig(f"tcp:127.0.0.1:{port}")) as link:
        first = await link.wait_message("HEARTBEAT", WAIT)
        assert first is not None and first.get_seq() == 1
        again = await link.wait_message("HEARTBEAT", WAIT, lambda m: m.get_seq() == 2)
        assert again is not None, "the link did not come back after its peer hung up"
        done.set()
    return connections


def test_a_tcp_link_whose_peer_hangs_up_comes_back() -> None:
    assert asyncio.run(_peer_closes()) == 2
