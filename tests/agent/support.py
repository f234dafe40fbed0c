"""Test support for the agent tests: an emulated fleet serving on free loopback ports in
the test's own event loop (stopped and started again on the same ports when a test needs a
restarted vehicle), the connection strings its vehicles answer on, a test publisher of
formation commands playing the ground station, a relay that can silence or rewrite a
vehicle's MAVLink, and MAVLink messages as the agent's link decodes them."""

from __future__ import annotations

import asyncio
import contextlib
import socket
from asyncio import Queue
from collections.abc import AsyncIterator, Callable, Sequence
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicle.emulator import Emulator, EmulatorConfig
from sim_vehicle.vehicle import VehicleOptions
from tests.netutil import free_port, free_port_block, zenoh_endpoint
from vehicle_link.agent import AgentConfig
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand, M, StatusEvent, bus_clock
from vehicle_link.bus.schema import Message as BusMessage  # not a MAVLink one
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.control import ControlParams
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mavlink_io import LinkConfig, Message
from vehicle_link.mission.schema import Scenario

#: Radial stiffness 2 k_s r_a^2 = 8 1/s: stable with a 20 Hz loop on 20 Hz telemetry (the
#: paper's k_s = 5 gives 40 1/s, which needs the 50 Hz loop of the reference scenarios).
K_S = 1.0
R_A = 2.0


class Serving:
    """An emulated fleet on fixed ports; `stop` then `start` gives a new fleet on the same
    ports (every vehicle on the ground, disarmed, at its home), as a restarted SITL."""

    def __init__(self, config: EmulatorConfig) -> None:
        self.config = config
        self.emulator = Emulator(config)
        self._stop = asyncio.Event()
        self._serving: asyncio.Task[None] | None = None

    async def start(self) -> None:
        if self._serving is not None:
            self.emulator = Emulator(self.config)
        await self.emulator.start()
        self._stop = asyncio.Event()
        self._serving = asyncio.create_task(self.emulator.serve(self._stop))

    async def stop(self) -> None:
        self._stop.set()
        if self._serving is not None:
            with contextlib.suppress(Exception):
                await self._serving
        with contextlib.suppress(Exception):
            await self.emulator.close()


@asynccontextmanager
async def ground_and_agent_buses() -> AsyncIterator[tuple[Bus, Bus]]:
    """Two Zenoh peer sessions on loopback: the test's ground station, listening, and the
    agents' session, connected to it."""
    endpoint = zenoh_endpoint()
    async with (
        Bus(BusConfig(listen=(endpoint,))) as gcs,
        Bus(BusConfig(connect=(endpoint,))) as agents,
    ):
        yield gcs, agents


@asynccontextmanager
async def serving(
    flavour: str,
    count: int = 1,
    scenario: Scenario | None = None,
    signing_key: bytes | None = None,
    base_port: int | None = None,
) -> AsyncIterator[tuple[Serving, list[str]]]:
    """`count` vehicles of `flavour` serving until the block ends (on free ports unless
    base_port is given); yields the fleet and each vehicle's connection string."""
    template, _, stride = LAYOUTS[flavour]
    kind = socket.SOCK_STREAM if flavour == "ardupilot" else socket.SOCK_DGRAM
    base = base_port or free_port_block(count, stride, kind)
    fleet = Serving(EmulatorConfig(
        count=count, flavour=flavour, base_port=base, px4_local_base=0, scenario=scenario,
        vehicle=VehicleOptions(ready_delay=1.0), signing_key=signing_key,
    ))  # fmt: skip
    await fleet.start()
    try:
        yield fleet, [template.format(port=base + stride * i) for i in range(count)]
    finally:
        await fleet.stop()


@asynccontextmanager
async def emulated(
    flavour: str,
    count: int = 1,
    scenario: Scenario | None = None,
    signing_key: bytes | None = None,
) -> AsyncIterator[tuple[Emulator, list[str]]]:
    """`count` vehicles of `flavour` serving until the block ends (the emulator may also be
    closed inside the block); yields the emulator and each vehicle's connection string."""
    async with serving(flavour, count, scenario, signing_key) as (fleet, urls):
        yield fleet.emulator, urls


def agent_config(
    vehicle_id: int, url: str, mission: str, scenario: Scenario, **options: Any
) -> AgentConfig:
    """An agent of `scenario` (its origin and envelope) on `url`."""
    return AgentConfig(
        vehicle_id=vehicle_id,
        mission=mission,
        link=LinkConfig(url),
        origin=scenario.origin,
        control=ControlParams(envelope=scenario.envelope, avoidance=scenario.avoidance),
        **options,
    )


@dataclass(frozen=True)
class Centre:
    """A formation centre at `p` (m, ENU) at bus time t0 (s), moving at `v` (m/s)."""

    p: tuple[float, float, float]
    v: tuple[float, float, float] = (0.0, 0.0, 0.0)
    t0: float = field(default_factory=bus_clock)

    def at(self, t: float) -> np.ndarray:
        return np.add(self.p, np.multiply(self.v, t - self.t0))


async def publish_formation(
    bus: Bus, mission: str, members: Sequence[int], centre: Centre, k_r: float = 5.0
) -> None:
    """The formation command around `centre` at 10 Hz, until cancelled."""
    seq = 0
    while True:
        seq += 1
        t = bus_clock()
        bus.publish(
            keys.formation_command(mission),
            FormationCommand(
                t=t,
                seq=seq,
                centre=tuple(centre.at(t)),
                v_c=centre.v,
                a_c=(0.0, 0.0, 0.0),
                members=tuple(members),
                r_a=R_A,
                k_s=K_S,
                k_r=k_r,
                saturation=3.0,
            ),
        )
        await asyncio.sleep(0.1)  # the command rate


def watch(bus: Bus, mission: str, vehicle_id: int | str, topic: str, kind: type[M]) -> Queue[M]:
    """Every `kind` message of a vehicle's topic (vehicle_id "*": all vehicles), queued."""
    queue: Queue[M] = Queue()
    bus.subscribe(keys.vehicle(mission, vehicle_id, topic), kind, lambda _k, m: queue.put_nowait(m))
    return queue


async def until_status(events: Queue[StatusEvent], status: str) -> StatusEvent:
    """The next status event with `status` (the ones before it are consumed)."""
    while (event := await events.get()).status != status:
        pass
    return event


def packed(msg: Message, sender: Message) -> bytes:
    """msg on the wire as if `sender`'s system and component had sent it."""
    mav = mavlink.MAVLink(None, sender.get_srcSystem(), sender.get_srcComponent())
    return bytes(msg.pack(mav))


def decoded(msg: Message, system: int = 1) -> Message:
    """msg as the agent's link hands it over: packed by `system`'s autopilot, then parsed."""
    mav = mavlink.MAVLink(None, system, mavlink.MAV_COMP_ID_AUTOPILOT1)
    return mav.decode(bytearray(msg.pack(mav)))


def forward(msg: Message) -> bytes:
    """A relayed message as it came (the default `Relay.rewrite`)."""
    return bytes(msg.get_msgbuf())


class Relay:
    """A loopback relay between an agent and one emulated vehicle that goes silent while
    `paused` (drops every byte both ways, connections stay up): a radio out of range.
    With `rewrite`, every MAVLink message from the vehicle is parsed and replaced by the
    bytes rewrite(msg) returns (`forward` passes it on, `packed` sends another one).

    TCP: agents connect to `port`, each connection relayed to the vehicle's TCP server.
    UDP (PX4 layout): the vehicle sends to `port` (its remote), relayed to the agent's
    `udpin` port, and the agent's replies go back to the vehicle."""

    def __init__(
        self, kind: int, upstream: int, rewrite: Callable[[Message], bytes] | None = None
    ) -> None:
        self.kind, self.upstream, self.paused = kind, upstream, False
        self.rewrite = rewrite
        self.port = free_port(kind)
        self._closers: list[Callable[[], object]] = []

    def from_vehicle(self) -> Callable[[bytes], bytes]:
        """What one stream of the vehicle's bytes is relayed as (`rewrite` applied with a
        parser of its own, which keeps the stream's framing across reads)."""
        rewrite = self.rewrite
        if rewrite is None:
            return lambda data: data
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True  # bytes that are no message come through as BAD_DATA
        return lambda data: b"".join(rewrite(m) for m in parser.parse_buffer(data) or ())

    async def __aenter__(self) -> Relay:
        loop = asyncio.get_running_loop()
        if self.kind == socket.SOCK_STREAM:
            server = await asyncio.start_server(self._client, "127.0.0.1", self.port)
            self._closers.append(server.close)
        else:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _UdpRelay(self), local_addr=("127.0.0.1", self.port)
            )
            self._closers.append(transport.close)
        return self

    async def __aexit__(self, *exc: object) -> None:
        for close in reversed(self._closers):
            close()

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.upstream)
        except OSError:
            writer.close()
            return
        self._closers += [writer.close, up_writer.close]
        await asyncio.gather(
            self._pump(reader, up_writer, lambda data: data),
            self._pump(up_reader, writer, self.from_vehicle()),
            return_exceptions=True,
        )

    async def _pump(
        self,
        reader: asyncio.StreamReader,
        writer: asyncio.StreamWriter,
        relayed: Callable[[bytes], bytes],
    ) -> None:
        try:
            while data := await reader.read(65536):
                if not self.paused:
                    writer.write(relayed(data))
        finally:
            writer.close()


class _UdpRelay(asyncio.DatagramProtocol):
    def __init__(self, relay: Relay) -> None:
        self.relay = relay
        self.agent = ("127.0.0.1", relay.upstream)
        self.vehicle: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None
        self.relayed = relay.from_vehicle()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        sender = (str(addr[0]), int(addr[1]))
        if sender != self.agent:
            self.vehicle, data = sender, self.relayed(data)
        to = self.agent if sender != self.agent else self.vehicle
        if to is not None and self.transport is not None and not self.relay.paused:
            self.transport.sendto(data, to)


@asynccontextmanager
async def relayed(
    flavour: str, scenario: Scenario, rewrite: Callable[[Message], bytes] | None = None
) -> AsyncIterator[tuple[Serving, Relay, str]]:
    """One vehicle of `flavour` serving behind a `Relay`; yields the fleet, the relay and
    the connection string an agent uses to reach the vehicle through it."""
    async with contextlib.AsyncExitStack() as stack:
        if flavour == "ardupilot":
            fleet, urls = await stack.enter_async_context(serving(flavour, 1, scenario))
            upstream = int(urls[0].rpartition(":")[2])
            relay = await stack.enter_async_context(Relay(socket.SOCK_STREAM, upstream, rewrite))
            url = f"tcp:127.0.0.1:{relay.port}"
        else:
            agent_port = free_port(socket.SOCK_DGRAM)
            relay = await stack.enter_async_context(Relay(socket.SOCK_DGRAM, agent_port, rewrite))
            fleet, _ = await stack.enter_async_context(
                serving(flavour, 1, scenario, base_port=relay.port)
            )
            url = f"udpin:127.0.0.1:{agent_port}"
        yield fleet, relay, url


class RecordingBus(Bus):
    """A bus that is never opened: what is published on it is kept in `published`, for
    tests of an agent's message handlers."""

    def __init__(self) -> None:
        super().__init__(BusConfig())
        self.published: list[tuple[str, BusMessage]] = []

    def publish(self, key: str, message: BusMessage) -> None:
        self.published.append((key, message))
