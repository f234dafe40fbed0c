"""The per-vehicle agent: one autopilot link, one bus identity, the control loop.

Per agent: a `MavlinkLink` (one reader), the `Autopilot` profile detected from the
HEARTBEAT, and the bus. The control loop runs at `rate` Hz and also right away whenever a
formation command arrives (event-driven, the period is the floor rate). Each step decides
the failsafe action, computes the setpoint and streams it, and publishes the vehicle state.
Every status transition is logged and published as a StatusEvent.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_link.autopilot import Autopilot
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    MAX_ID,
    FormationCommand,
    Observation,
    StatusEvent,
    VehicleState,
    bus_clock,
)
from vehicle_link.bus.zenoh_io import Bus
from vehicle_link.control import ControlParams, OwnState, formation_setpoint
from vehicle_link.failsafe import Action, Decision, FailsafeParams, decide
from vehicle_link.frames import geodetic_to_enu
from vehicle_link.laws.checks import require_positive
from vehicle_link.laws.envelope import apply_envelope
from vehicle_link.mavlink_io import MAV_RESULT_ACCEPTED, LinkConfig, MavlinkLink, Message
from vehicle_link.mission.schema import Origin

log = logging.getLogger(__name__)

#: Launch attempts while the autopilot answers "temporarily rejected".
LAUNCH_ATTEMPTS = 5
#: Seconds between attempts to open a MAVLink connection that refuses.
RECONNECT_DELAY = 1.0
#: Telemetry the agent needs, message id -> Hz; GLOBAL_POSITION_INT (33) comes at the
#: control rate (at least 20 Hz): the sphere law closes its loop on it.
STREAMS = {33: 20.0, 32: 10.0, 1: 2.0, 245: 2.0}  # GPI, LOCAL_POSITION_NED, SYS_STATUS, EXT


@dataclass(frozen=True)
class AgentConfig:
    """vehicle_id: the agent's bus identity; mission: bus mission name; rate: control loop
    floor rate (Hz); takeoff_altitude: first climb (m above home) before joining."""

    vehicle_id: int
    mission: str
    link: LinkConfig
    origin: Origin
    control: ControlParams
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)
    autopilot: str = "auto"
    rate: float = 20.0
    takeoff_altitude: float = 3.0
    connect_timeout: float = 30.0

    def __post_init__(self) -> None:
        require_positive(self, "rate", "takeoff_altitude", "connect_timeout")
        keys.check_mission(self.mission)
        if not 1 <= self.vehicle_id <= MAX_ID:
            raise ValueError(f"id: vehicle ids are 1..{MAX_ID}, got {self.vehicle_id}")


class Agent:
    """One vehicle's agent. `await Agent(config, bus).run(stop)` flies until stop is set."""

    def __init__(self, config: AgentConfig, bus: Bus, clock: Callable[[], float] = bus_clock):
        self.config = config
        self.bus = bus
        self.clock = clock
        self.status = "starting"
        self.command: FormationCommand | None = None
        self.command_time: float | None = None
        self.neighbours: dict[int, VehicleState] = {}
        self.own: OwnState | None = None
        self.decision: Decision | None = None
        self.setpoints_sent = 0
        self._seq = 0
        self._turn = np.zeros((1, 0), dtype=np.int8)
        self._wake = asyncio.Event()
        self._commanded = asyncio.Event()  # a ground station is there: time to launch
        self._prestreamed = asyncio.Event()  # setpoints have streamed `prestream` seconds
        self._streaming_since: float | None = None
        self._autopilot: Autopilot | None = None
        self._link: MavlinkLink | None = None
        self._flying = False
        self._final_action_sent = False
        self.observations_dropped: Counter[str] = Counter()

    # --- bus -----------------------------------------------------------------------------
    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def _set_status(self, status: str, detail: str) -> None:
        if status == self.status:
            return
        log.info("vehicle %d: %s -> %s (%s)", self.config.vehicle_id, self.status, status, detail)
        self.status = status
        event = StatusEvent(
            id=self.config.vehicle_id,
            t=self.clock(),
            seq=self._next_seq(),
            status=status,
            detail=detail[:500],
        )
        self.bus.publish(keys.vehicle(self.config.mission, self.config.vehicle_id, "status"), event)

    def _on_command(self, _key: str, command: FormationCommand) -> None:
        if (
            self.command is not None
            and command.seq <= self.command.seq
            and command.t <= self.command.t
        ):
            return  # an older or repeated command
        self.command, self.command_time = command, self.clock()
        self._commanded.set()
        self._wake.set()

    def _on_neighbour(self, _key: str, state: VehicleState) -> None:
        if state.id != self.config.vehicle_id:
            self.neighbours[state.id] = state

    # --- vehicle ---------------------------------------------------------------------------
    def _on_position(self, msg: Message) -> None:
        p = geodetic_to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, self.config.origin)
        v = (msg.vy * 0.01, msg.vx * 0.01, -msg.vz * 0.01)  # NED cm/s -> ENU m/s
        self.own = OwnState(
            id=self.config.vehicle_id,
            t=self.clock(),
            p=(float(p[0]), float(p[1]), float(p[2])),
            v=v,
        )

    def _on_camera(self, msg: Message) -> None:
        """CAMERA_TRACKING_GEO_STATUS -> an Observation on the bus (mission frame); one that
        is not active or not valid is dropped and counted in `observations_dropped`."""
        if msg.tracking_status != mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE:
            return
        p = geodetic_to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt, self.config.origin)
        has_velocity = all(math.isfinite(x) for x in (msg.vel_n, msg.vel_e, msg.vel_acc))
        try:
            observation = Observation(
                observer=self.config.vehicle_id,
                t=self.clock(),
                seq=self._next_seq(),
                p=(float(p[0]), float(p[1])),
                h_acc=float(msg.h_acc),
                v=(float(msg.vel_e), float(msg.vel_n)) if has_velocity else None,
                vel_acc=float(msg.vel_acc) if has_velocity else None,
                dist=float(msg.dist) if math.isfinite(msg.dist) and msg.dist >= 0 else None,
            )
        except ValueError as exc:
            self.observations_dropped[str(exc).partition(":")[0]] += 1
            return
        key = keys.vehicle(self.config.mission, self.config.vehicle_id, "observation")
        self.bus.publish(key, observation)

    def _publish_state(self, autopilot: Autopilot, link: MavlinkLink) -> None:
        if self.own is None or link.heartbeat is None:
            return
        battery = link.last.get("SYS_STATUS")
        remaining = (
            None
            if battery is None or battery.battery_remaining < 0
            else (battery.battery_remaining / 100.0)
        )
        state = VehicleState(
            id=self.config.vehicle_id,
            t=self.own.t,
            seq=self._next_seq(),
            p=self.own.p,
            v=self.own.v,
            autopilot=autopilot.name,
            mode=autopilot.mode_name(link.heartbeat),
            armed=bool(link.heartbeat.base_mode & 128),
            status=self.status,
            battery=remaining,
        )
        self.bus.publish(keys.vehicle(self.config.mission, self.config.vehicle_id, "state"), state)

    async def _connect(self, link: MavlinkLink) -> Autopilot:
        self._set_status("connecting", f"waiting for a heartbeat on {self.config.link.url}")
        heartbeat = await link.wait_autopilot(self.config.connect_timeout)
        if heartbeat is None:
            raise TimeoutError(f"no autopilot heartbeat on {self.config.link.url}")
        if self.config.autopilot == "auto":
            profile = Autopilot.for_heartbeat(heartbeat)
        else:
            profile = Autopilot.named(self.config.autopilot)
        autopilot = profile(link)
        results = await autopilot.request_streams({**STREAMS, 33: max(20.0, self.config.rate)})
        log.info("vehicle %d: %s, streams %s", self.config.vehicle_id, profile.name, results)
        link.subscribe("GLOBAL_POSITION_INT", self._on_position)
        link.subscribe("CAMERA_TRACKING_GEO_STATUS", self._on_camera)
        position = await link.wait_message("GLOBAL_POSITION_INT", self.config.connect_timeout)
        if position is None:
            raise TimeoutError("no GLOBAL_POSITION_INT: the position estimate is not streaming")
        self._on_position(position)
        self._set_status("ready", f"{profile.name}, position estimate streaming")
        return autopilot

    async def _launch(self, autopilot: Autopilot, link: MavlinkLink) -> None:
        """Arm, then the autopilot's own way into setpoint flight; setpoints stream meanwhile."""
        self._set_status("taking-off", "arming")
        result = await autopilot.arm_when_ready(self.config.connect_timeout)
        if result != MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"arming refused (MAV_RESULT {result})")
        await asyncio.wait_for(self._prestreamed.wait(), self.config.connect_timeout)
        for _ in range(LAUNCH_ATTEMPTS):
            result = await autopilot.launch(self.config.takeoff_altitude)
            if result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
                break
            await link.wait_message("HEARTBEAT", 2.0)  # not yet: try again a beat later
        if result != MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"{autopilot.name} launch refused (MAV_RESULT {result})")
        self._flying = True

    # --- control ---------------------------------------------------------------------------
    def _hold_velocity(self, own: OwnState) -> np.ndarray:
        """Zero velocity, through the envelope (a vehicle below the floor still climbs)."""
        safe = apply_envelope(np.array([own.p]), np.zeros((1, 3)), self.config.control.envelope)
        return np.asarray(safe.v[0])

    async def step(self) -> None:
        """One control step: failsafe decision, setpoint, state publication."""
        autopilot, link = self._autopilot, self._link
        if autopilot is None or link is None or self.own is None:
            return
        now = self.clock()
        age = link.heartbeat_age()
        self.decision = decide(
            now,
            self.command_time,
            None if age == float("inf") else now - age,
            self.config.failsafe,
        )
        # the last reported position, carried forward to now with the reported velocity
        lag = min(max(now - self.own.t, 0.0), self.config.control.max_extrapolation)
        p_now = np.add(self.own.p, np.multiply(self.own.v, lag))
        own = OwnState(self.own.id, now, (p_now[0], p_now[1], p_now[2]), self.own.v)
        v, a = self._hold_velocity(own), None
        if self._flying:
            self._set_status(self.decision.status, self.decision.reason)
            action = self.decision.action
            if action in (Action.LAND, Action.RTL):
                if not self._final_action_sent:
                    self._final_action_sent = True
                    result = await (autopilot.land() if action is Action.LAND else autopilot.rtl())
                    log.info("vehicle %d: %s -> MAV_RESULT %s", own.id, action, result)
                self._publish_state(autopilot, link)
                return  # the autopilot flies its own landing: no more setpoints
            if action is Action.FORMATION and self.command is not None:
                out = formation_setpoint(
                    own, self.command, self.neighbours, self.config.control, self._turn
                )
                self._turn = out.turn
                v, a = out.v[0], out.a[0]
        autopilot.send_velocity(v, a)
        self.setpoints_sent += 1
        if self._streaming_since is None:
            self._streaming_since = time.monotonic()
        if time.monotonic() - self._streaming_since >= autopilot.prestream:
            self._prestreamed.set()
        self._publish_state(autopilot, link)

    async def _loop(self, stop: asyncio.Event) -> None:
        period = 1.0 / self.config.rate
        while not stop.is_set():
            self._wake.clear()
            await self.step()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), period)

    async def run(self, stop: asyncio.Event) -> None:
        """Connect, wait on the ground for the first formation command (a ground station
        is up), launch, and fly the formation until stop is set."""
        mission, vid = self.config.mission, self.config.vehicle_id
        self.bus.subscribe(keys.formation_command(mission), FormationCommand, self._on_command)
        self.bus.subscribe(keys.vehicle(mission, "*", "state"), VehicleState, self._on_neighbour)
        self.bus.declare_presence(keys.vehicle_presence(mission, vid))
        link = MavlinkLink(self.config.link)
        while True:  # an autopilot that is not up yet: keep trying, as a GCS does
            try:
                await link.open()
                break
            except OSError as exc:
                self._set_status("connecting", f"{self.config.link.url}: {exc.strerror or exc}")
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), RECONNECT_DELAY)
                if stop.is_set():
                    return
        try:
            self._link = link
            self._autopilot = await self._connect(link)
            async with asyncio.TaskGroup() as tasks:
                loop = tasks.create_task(self._loop(stop))
                waiting = tasks.create_task(self._commanded.wait())
                await asyncio.wait(
                    [waiting, tasks.create_task(stop.wait())], return_when=asyncio.FIRST_COMPLETED
                )
                if self._commanded.is_set() and not stop.is_set():
                    await self._launch(self._autopilot, link)
                waiting.cancel()
                await stop.wait()
                await loop
            self._set_status("stopped", "agent stopped")
        finally:
            await link.close()
