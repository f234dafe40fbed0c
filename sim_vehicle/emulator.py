"""The emulator: N vehicles, their endpoints, the fleet physics and the telemetry schedule.

One asyncio task steps the whole fleet at 1/dt Hz of simulated time (50 Hz by default) and
sends every stream that is due; the simulated clock runs `speedup` times faster than the wall
clock, and every rate and timeout is in simulated time.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim_vehicle.codec import Encoder, Message
from sim_vehicle.flavours import FLAVOURS
from sim_vehicle.fleet import GROUND_TOL, Fleet
from sim_vehicle.telemetry import Geo, camera_tracking_geo_status
from sim_vehicle.transport import Endpoint, Link, TcpEndpoint, UdpEndpoint
from sim_vehicle.truth_log import TruthLog
from sim_vehicle.vehicle import Vehicle, VehicleOptions
from sim_vehicle.world import World
from vehicle_link.laws.camera import CameraConfig
from vehicle_link.laws.checks import require_nonnegative
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mission.schema import Origin, Scenario, VehicleModel

DEFAULT_ORIGIN = Origin(47.397742, 8.545594, 488.0)
#: Spacing (m) of the default parking grid, 10 vehicles per row.
GRID_SPACING = 5.0
#: A message whose fields make the protocol handler fail is counted as bad, never fatal.
HANDLER_ERRORS = (ValueError, TypeError, OverflowError, KeyError, IndexError, AttributeError)
#: A wall-clock lag (s) beyond which the clock stops trying to catch up.
MAX_LAG = 0.5


@dataclass(frozen=True)
class EmulatorConfig:
    """count vehicles of `flavour`; base_port 0 = ephemeral ports (tests). px4_local_base:
    first local UDP port of the PX4 layout (None = base_port + 40, 0 = ephemeral). first:
    index of the scenario vehicle emulated as vehicle 0 (one host's share of a swarm).
    signing_key: one MAVLink 2 signing key for every vehicle; signing_keys instead: one per
    vehicle, in order (each accepts only frames signed with its own, and signs with it)."""

    count: int = 1
    first: int = 0
    flavour: str = "ardupilot"
    base_port: int | None = None
    bind: str = "127.0.0.1"
    remote_host: str = "127.0.0.1"
    px4_local_base: int | None = None
    speedup: float = 1.0
    dt: float = 0.02
    signing_key: bytes | None = field(default=None, repr=False)
    signing_keys: tuple[bytes, ...] = field(default=(), repr=False)
    scenario: Scenario | None = None
    vehicle: VehicleOptions = field(default_factory=VehicleOptions)
    camera: CameraConfig = field(default_factory=CameraConfig)
    seed: int = 0
    #: keep ground truth and observations in memory (grows with the run; off for long runs)
    record: bool = True
    #: write the ground truth to this JSON Lines file as the run goes (sim_vehicle.truth_log)
    truth_log: Path | None = None
    truth_rate: float = 10.0
    #: targets wait at their start until `start_targets` (`swarm emulate` calls it on
    #: SIGUSR1, which `swarm up` sends when the formation starts): the run's t = 0 is then
    #: the headless run's, drones at their start positions and target at its start
    targets_wait: bool = False

    def __post_init__(self) -> None:
        if self.first < 0:
            raise ValueError(f"first: must be >= 0, got {self.first}")
        if self.count < 1:
            raise ValueError(f"count: must be >= 1, got {self.count}")
        require_nonnegative(self, "seed")
        if self.flavour not in FLAVOURS:
            raise ValueError(f"flavour: must be one of {', '.join(FLAVOURS)}")
        if not self.speedup > 0:
            raise ValueError(f"speedup: must be > 0, got {self.speedup}")
        if self.base_port is not None and not 0 <= self.base_port <= 65535:
            raise ValueError(f"base-port: a port is 1..65535, got {self.base_port}")
        top = max(max(p or 0 for p in self.ports(i)) for i in (0, self.count - 1))
        if top > 65535:
            raise ValueError(
                f"base-port: {self.port} leaves no room for {self.count} vehicles "
                f"(their ports go up to {top})"
            )
        if self.signing_keys and (
            self.signing_key is not None or len(self.signing_keys) != self.count
        ):
            raise ValueError(
                f"signing-keys: one per vehicle ({self.count}) and no fleet-wide signing_key"
            )

    def ports(self, i: int) -> tuple[int, int | None]:
        """Vehicle i's local port (0: ephemeral) and, for PX4, the remote (agent) port."""
        c, layout = self.port, LAYOUTS[self.flavour]
        if self.flavour == "ardupilot":
            return (layout.port(i, c) if c else 0), None
        local = c + 40 if self.px4_local_base is None else self.px4_local_base
        return (layout.port(i, local) if local else 0), layout.port(i, c)

    def key_of(self, i: int) -> bytes | None:
        """The signing key of vehicle i (0-based; None: unsigned)."""
        return self.signing_keys[i] if self.signing_keys else self.signing_key

    @property
    def port(self) -> int:
        return LAYOUTS[self.flavour].base_port if self.base_port is None else self.base_port


def parking(config: EmulatorConfig) -> tuple[Origin, np.ndarray, float, VehicleModel]:
    """Origin, (N, 3) home positions on the ground (m, ENU), terrain height, model."""
    s = config.scenario
    ground = s.terrain_height if s else 0.0
    homes = np.zeros((config.count, 3))
    for i in range(config.count):
        if s is not None and config.first + i < s.n_vehicles:
            homes[i, :2] = s.vehicles[config.first + i].position[:2]
        else:
            homes[i, :2] = (GRID_SPACING * (i % 10), GRID_SPACING * (i // 10))
    homes[:, 2] = ground
    return (s.origin if s else DEFAULT_ORIGIN), homes, ground, (s.vehicle if s else VehicleModel())


class Emulator:
    """The whole emulated fleet. `start`, then `serve` until the stop event, then `close`."""

    def __init__(self, config: EmulatorConfig) -> None:
        self.config = config
        flavour = FLAVOURS[config.flavour]
        origin, homes, ground, model = parking(config)
        self.fleet = Fleet(homes, model, ground, config.dt, np.random.default_rng(config.seed))
        self.geo = Geo(self.fleet, origin)
        self.vehicles = [
            Vehicle(i, sysid % 254 + 1, flavour, self.fleet, self.geo, origin, config.vehicle)
            for i, sysid in enumerate(range(config.first, config.first + config.count))
        ]
        self.origin = origin
        s = config.scenario
        self._idle_since = np.full(config.count, np.inf)  # s, armed on the ground since
        self.world = World(
            s.targets if s else (),
            ground,
            config.camera,
            config.seed,
            s.obstacles if s else (),
            config.record,
        )
        self.encoders = [Encoder(v.sysid, config.key_of(v.i)) for v in self.vehicles]
        self.endpoints: list[Endpoint] = []
        #: Called with the simulated time (s) after every physics step (a watcher of the
        #: fleet's state: a recorder, a test waiting for a vehicle to get somewhere).
        self.on_tick: Callable[[float], None] | None = None
        self._targets_go = not config.targets_wait
        if config.targets_wait:
            self.world.targets_start = None
        self.truth = (
            None
            if config.truth_log is None
            else TruthLog(config.truth_log, config.truth_rate, config.speedup)
        )

    # -- lifecycle ---------------------------------------------------------------------------

    async def start(self) -> None:
        """Open every vehicle's endpoint (raises OSError if a port is taken)."""
        c = self.config
        try:
            for v in self.vehicles:
                sink = self._sink(v.i)
                local, remote = c.ports(v.i)
                if remote is None:
                    tcp = TcpEndpoint(sink, v.counters, c.key_of(v.i))
                    self.endpoints.append(tcp)
                    await tcp.open(c.bind, local)
                else:
                    udp = UdpEndpoint(sink, v.counters, c.key_of(v.i))
                    self.endpoints.append(udp)
                    await udp.open(c.bind, local, (c.remote_host, remote))
        except BaseException:
            await self.close()
            raise

    async def serve(self, stop: asyncio.Event) -> None:
        """Run the physics and telemetry until stop is set."""
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._clock(stop))

    async def close(self) -> None:
        for ep in self.endpoints:
            with contextlib.suppress(Exception):
                await ep.close()
        if self.truth is not None:
            self.truth.close()

    async def run(self, stop: asyncio.Event) -> None:
        await self.start()
        try:
            await self.serve(stop)
        finally:
            await self.close()

    def table(self) -> list[tuple[int, str, str]]:
        """(sysid, mode, connection string for a client) per vehicle."""
        rows = []
        for v, ep in zip(self.vehicles, self.endpoints, strict=True):
            host, port = ep.address
            if isinstance(ep, UdpEndpoint):
                url = f"udpin://0.0.0.0:{ep.remote[1]}  (vehicle on udp {host}:{port})"
            else:
                url = f"tcp://{host}:{port}"
            rows.append((v.sysid, v.mode_name, url))
        return rows

    # -- I/O ---------------------------------------------------------------------------------

    def _sink(self, i: int) -> Callable[[Link, list[Message]], None]:
        vehicle, encoder = self.vehicles[i], self.encoders[i]

        def receive(link: Link, msgs: list[Message]) -> None:
            out: list[bytes] = []
            for msg in msgs:
                try:
                    replies = vehicle.handle(msg, self.fleet.t)
                except (
                    ValueError,
                    TypeError,
                    OverflowError,
                    KeyError,
                    IndexError,
                    AttributeError,
                ) as exc:
                    vehicle.counters.bad += 1
                    reason = f"handler {type(exc).__name__}"
                    vehicle.counters.reasons[reason] = vehicle.counters.reasons.get(reason, 0) + 1
                    continue
                out.append(encoder.pack_all(replies))
            data = b"".join(out)
            if data:
                link.send(data)

        return receive

    def _send(self, i: int, msgs: list[Message]) -> None:
        if msgs and i < len(self.endpoints):
            self.endpoints[i].broadcast(self.encoders[i].pack_all(msgs))

    def failsafe(self, i: int, mode: str, text: str) -> None:
        """Vehicle i's autopilot takes over in `mode` and says `text` (fault injection)."""
        self._send(i, self.vehicles[i].failsafe(mode, text, self.fleet.t))

    def start_targets(self) -> None:
        """Let waiting targets start moving at the next physics step."""
        self._targets_go = True

    def _auto_disarm(self, t: float) -> None:
        """Disarm vehicles left armed on the ground without a take-off for their delay."""
        f = self.fleet
        idle = f.armed & (f.p[:, 2] <= f.ground + GROUND_TOL)
        for i in np.flatnonzero(idle):
            if self.vehicles[i].taking_off:
                idle[i] = False
        self._idle_since = np.where(idle, np.minimum(self._idle_since, t), np.inf)
        for i in np.flatnonzero(idle):
            delay = self.vehicles[i].auto_disarm_delay()
            if delay > 0 and t - self._idle_since[i] >= delay:
                self._send(int(i), self.vehicles[i].auto_disarm(t))
                self._idle_since[i] = np.inf

    def tick(self) -> None:
        """One physics step of the whole fleet, its events, and the telemetry due."""
        events = self.fleet.step()
        t = self.fleet.t
        if self.on_tick is not None:
            self.on_tick(t)
        for i in events.arrived:
            self._send(int(i), self.vehicles[int(i)].on_arrived(t))
        for i in events.touched_down:
            self._send(int(i), self.vehicles[int(i)].on_touchdown(t))
        for i in events.expired:
            self._send(int(i), self.vehicles[int(i)].on_deadline(t))
        self._auto_disarm(t)
        if self.world.targets_start is None and self._targets_go:
            self.world.targets_start = t
            if self.truth is not None:
                self.truth.event("targets-start", t)
        if self.truth is not None:
            self.truth.tick(t, self.fleet.p, self.world)
        if self.world.targets or len(self.world.obstacles):
            sigma_vel = self.config.camera.sigma_vel
            for obs in self.world.observe(t, self.fleet.p):
                msg = camera_tracking_geo_status(obs, self.origin, sigma_vel)
                self._send(obs.vehicle, [msg])
        for i, (v, ep) in enumerate(zip(self.vehicles, self.endpoints, strict=False)):
            if t >= v.next_any and ep.links:
                self._send(i, v.due(t))

    async def _clock(self, stop: asyncio.Event) -> None:
        loop = asyncio.get_running_loop()
        period = self.config.dt / self.config.speedup
        start, ticks0 = loop.time(), self.fleet.ticks
        while not stop.is_set():
            self.tick()
            wake = start + (self.fleet.ticks - ticks0) * period
            lag = loop.time() - wake
            if lag > MAX_LAG:
                start += lag
                wake += lag
            await asyncio.sleep(max(wake - loop.time(), 0.0))
