"""The per-vehicle agent: one autopilot link, one bus identity, the control loop.

Per agent: a `MavlinkLink` (one reader), the `Autopilot` profile detected from the
HEARTBEAT, and the bus. The control loop (`vehicle_link.stepping`, one for the agents of a
process) steps on deadlines `rate` Hz apart and also right away whenever a formation
command arrives (event-driven, the period is the floor rate). Each step decides the
failsafe action (`Agent.prepare`), computes the setpoint (with the process's other agents,
in one law step) and streams it (`Agent.finish`), and publishes the vehicle state.
Operator actions (`ActionRequest`) are acted on one at a time, as are launches. Every
status transition and every action's outcome is logged and published as a StatusEvent.
MAVLink messages that cannot be true (a position no vehicle can be at) are dropped and
counted in `Agent.drops`, with the setpoints a busy process could not send in time, as the
bus counts its own in `Bus.drops`; both are logged when they change (every DROP_LOG_PERIOD
s at most) and when the agent stops. The agent watches the rate of its position stream
(`RateWatch`: another ground station on the vehicle may have replaced it) and asks for it
again when it is starved; in flight, a control step STALL s or more after the one before
(the process was stopped or its event loop blocked) is reported as a stall.

A link session lasts from the autopilot's heartbeat until it is lost (no heartbeat for the
failsafe's heartbeat_timeout). Then the agent reports `link-lost` and waits for the vehicle:
a stream link (TCP, serial) is closed and opened again, a datagram link (UDP) is kept.
When a heartbeat comes back it detects the autopilot again, asks for its streams again and
takes the vehicle over as `failsafe.after_reconnect` says: launch it again, resume, or wait.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_link.action_decisions import REFUSED, UNDER_WAY, Step, remember, respond, screen
from vehicle_link.autopilot import AIRBORNE_HEIGHT, Autopilot, result_name
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    MAX_COORD,
    MAX_ID,
    MAX_SPEED,
    STAGING,
    ActionRequest,
    BusDecodeError,
    FormationCommand,
    Observation,
    StatusEvent,
    VehicleState,
    bus_clock,
    decode,
)
from vehicle_link.bus.zenoh_io import Bus
from vehicle_link.clock import clock
from vehicle_link.control import (
    ControlParams,
    FleetRow,
    OwnState,
    Swarm,
    anchored_reference,
    must_release,
    released,
    row_centre,
)
from vehicle_link.failsafe import (
    Action,
    Decision,
    FailsafeParams,
    Phase,
    Resume,
    after_reconnect,
    decide,
)
from vehicle_link.frames import Array, enu_of, enu_to_geodetic, geodetic_to_enu
from vehicle_link.laws.checks import require_positive
from vehicle_link.laws.command_law import Command
from vehicle_link.laws.envelope import apply_envelope, apply_envelope_row
from vehicle_link.laws.staging import station_integral, station_reference, within_reach
from vehicle_link.mavlink_io import MAV_RESULT_ACCEPTED, LinkConfig, MavlinkLink, Message
from vehicle_link.mavlink_units import GlobalPosition, degrees_of_e7, is_armed, no_fix
from vehicle_link.mission.schema import Origin
from vehicle_link.stepping import SETPOINT, Stepper
from vehicle_link.stream_watch import RateWatch, Verdict

log = logging.getLogger(__name__)

#: Launch attempts while the autopilot answers "temporarily rejected".
LAUNCH_ATTEMPTS = 5
#: Seconds between attempts to open a MAVLink connection that refuses.
RECONNECT_DELAY = 1.0
#: s after which a vehicle's presence, alive when its agent started, is asked for again
#: before the agent refuses: a killed agent's token leaves once its session is seen gone.
PREVIOUS_AGENT_LEAVES = 2.0
#: How the agent launches: on the first formation command, or on an arm-takeoff request.
LAUNCH_MODES = ("auto", "on-request")
#: Connection strings of datagram links: kept open while the vehicle is away.
DATAGRAM_PREFIXES = ("udpin:", "udpout:", "udp:")
#: The agent's phase for each way of taking a vehicle over again.
PHASE_OF = {
    Resume.WAIT: Phase.GROUND,
    Resume.LAUNCH: Phase.LAUNCHING,
    Resume.RESUME: Phase.FLYING,
    Resume.LEAVE: Phase.LANDING,
}
#: Telemetry the agent needs, message id -> Hz; GLOBAL_POSITION_INT (POSITION) comes at
#: the control rate (at least 20 Hz): the sphere law closes its loop on it.
POSITION = 33
STREAMS = {POSITION: 20.0, 1: 2.0, 245: 2.0}  # and SYS_STATUS, EXTENDED_SYS_STATE
#: Seconds a stalled agent waits for its link's next position before it steps again.
CATCH_UP = 0.2
#: Seconds between two looks at the drop counters (logged when they changed).
DROP_LOG_PERIOD = 10.0
#: Autopilot messages (STATUSTEXT) kept for the reasons of refusals; the same text is
#: relayed on the bus at most every TEXT_REPEAT s.
TEXTS_KEPT = 8
TEXT_REPEAT = 10.0
#: Characters of a full STATUSTEXT chunk (its text field).
TEXT_CHUNK = 50
#: Autopilot messages a refusal quotes, the newest.
TEXTS_QUOTED = 3


def mission_position(lat: float, lon: float, alt: float, origin: Origin) -> Array:
    """A geodetic position (deg, deg, m AMSL) in the mission frame (ENU, m). Raises
    ValueError with a short reason where no vehicle or target can be: "no fix" (0/0, what
    an autopilot reports before its first fix), "not a position" (lat/lon out of range),
    "not finite", "too far" (beyond the bus schema's MAX_COORD from the origin)."""
    if no_fix(lat, lon):
        raise ValueError("no fix")
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
        raise ValueError("not a position")
    p = geodetic_to_enu(lat, lon, alt, origin)
    if not np.all(np.isfinite(p)):
        raise ValueError("not finite")
    if math.hypot(p[0], p[1], p[2]) > MAX_COORD:
        raise ValueError("too far")
    return p


class DropLog:
    """Logs a drop counter ((key or message, reason) -> count) when it has changed: at
    most every DROP_LOG_PERIOD s on `tick`, and on `flush`."""

    def __init__(self, name: str, counter: Counter[tuple[str, str]]) -> None:
        self.name, self.counter = name, counter
        self._logged: Counter[tuple[str, str]] = Counter()
        self._next = -math.inf

    def tick(self, now: float) -> None:
        """Flush if DROP_LOG_PERIOD s have passed since the last look (now: monotonic s)."""
        if now >= self._next:
            self._next = now + DROP_LOG_PERIOD
            self.flush()

    def flush(self) -> None:
        if self.counter != self._logged:
            totals = ", ".join(
                f"{what} {why}: {n}" for (what, why), n in sorted(self.counter.items())
            )
            log.warning("%s dropped (totals): %s", self.name, totals)
            self._logged = Counter(self.counter)


@dataclass(frozen=True)
class AgentConfig:
    """vehicle_id: the agent's bus identity; mission: bus mission name; rate: control loop
    floor rate (Hz); takeoff_altitude: first climb (m above home) before joining; launch:
    one of LAUNCH_MODES; connect_timeout: s allowed for the first heartbeat and the position
    estimate; arm_timeout: s a launch retries arming while the autopilot is not ready (a
    cold ArduCopter's EKF takes GPS some 40 s after boot)."""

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
    launch: str = "auto"
    arm_timeout: float = 120.0

    def __post_init__(self) -> None:
        require_positive(self, "rate", "takeoff_altitude", "connect_timeout", "arm_timeout")
        if self.launch not in LAUNCH_MODES:
            raise ValueError(f"launch: one of {', '.join(LAUNCH_MODES)}, got {self.launch!r}")
        keys.check_mission(self.mission)
        if not 1 <= self.vehicle_id <= MAX_ID:
            raise ValueError(f"id: vehicle ids are 1..{MAX_ID}, got {self.vehicle_id}")


@dataclass(frozen=True)
class Pending:
    """A control step waiting for its formation setpoint (`Agent.prepare`): the agent's
    row of the law, the command it flies, and while staging its hold's integral (1, 3)
    m·s (None: not staging)."""

    row: FleetRow
    command: FormationCommand
    integral: np.ndarray | None


class MissionFeed:
    """What the agents of one process read from the bus, subscribed to once for all of
    them: the latest state of every vehicle, the formation commands and the operator
    requests, each decoded once and handed to every agent. The process's own agents put
    their states in the table directly; only the others' are decoded. (With 50 agents in
    one process, decoding every state once per agent took more than a core.) `sole`: the
    only feed of its mission on this bus, so the states the bus put itself are its own
    agents' and are not delivered back to it (100 agents: 2000 states a second). `drop_log`
    logs the bus's drops, once for all of them. `stepper` steps all of them together
    (`vehicle_link.stepping`)."""

    def __init__(self, bus: Bus, mission: str, *, sole: bool = False) -> None:
        self.bus, self.mission = bus, mission
        self.drop_log = DropLog("bus", bus.drops)
        self.states: dict[int, VehicleState] = {}
        self.agents: dict[int, Agent] = {}
        self.stepper = Stepper(self)
        bus.subscribe_raw(keys.vehicle(mission, "*", "state"), self._on_state, remote_only=sole)
        bus.subscribe(keys.formation_command(mission), FormationCommand, self._on_command)
        bus.subscribe(keys.action(mission), ActionRequest, self._on_action)

    def _on_state(self, key: str, payload: bytes) -> None:
        if keys.vehicle_id_of(key) in self.agents:
            return  # one of ours: already in the table
        try:
            state = decode(payload, VehicleState)
        except BusDecodeError as exc:
            self.bus.drops[(key, str(exc))] += 1
            return
        self.states[state.id] = state

    def _on_command(self, _key: str, command: FormationCommand) -> None:
        for agent in self.agents.values():
            agent.on_command(command)
        self.stepper.wake()

    def _on_action(self, _key: str, request: ActionRequest) -> None:
        for agent in self.agents.values():
            agent.on_action(request)


class Agent:
    """One vehicle's agent. `await Agent(config, bus).run(stop)` flies until stop is set.
    The agents of one process share one `MissionFeed` (`swarm agent --all` does); without
    one, an agent subscribes for itself."""

    def __init__(
        self,
        config: AgentConfig,
        bus: Bus,
        clock: Callable[[], float] = bus_clock,
        feed: MissionFeed | None = None,
    ):
        if feed is not None and feed.mission != config.mission:
            raise ValueError(f"feed: of mission {feed.mission!r}, not {config.mission!r}")
        self.config = config
        self.bus = bus
        self.clock = clock
        self.status = "starting"
        self.command: FormationCommand | None = None
        self.command_time: float | None = None
        self.joined = False  # once in a formation command's members (or leading one)
        self._feed = feed
        self.neighbours: dict[int, VehicleState] = {}
        self.own: OwnState | None = None
        self.decision: Decision | None = None
        self.setpoints_sent = 0
        self._seq = 0
        self._turn = np.zeros((1, 0), dtype=np.int8)
        self._station: tuple[float, np.ndarray] | None = None  # staging: (t s, integral m·s)
        #: anchored setpoints: (reference m, t s, the velocity sent then m/s), mission frame
        self._reference: tuple[np.ndarray, float, np.ndarray] | None = None
        self._nudge: Callable[[], None] = lambda: None  # a step at once, once flying
        self._landings: set[asyncio.Task[None]] = set()  # failsafe landings under way
        self._commanded = asyncio.Event()  # a ground station is there: time to launch
        self._prestreamed = asyncio.Event()  # setpoints have streamed `prestream` seconds
        self._streaming_since: float | None = None
        self._autopilot: Autopilot | None = None  # set while a link session is up
        self._link: MavlinkLink | None = None
        self.phase = Phase.GROUND
        self._held = False  # an operator's hold, until start
        self._launched: float | None = None  # bus clock time of the last launch
        #: monotonic s since the vehicle is in setpoint flight at the agent's word (None:
        #: not, or not yet again); heartbeats after it tell a disarm or another mode
        self._obeyed_since: float | None = None
        self._texts: deque[tuple[float, str]] = deque(maxlen=TEXTS_KEPT)  # STATUSTEXT
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> its chunks so far
        self._auto_launch = config.launch == "auto"  # the first command launches
        self._lost = asyncio.Event()  # this link session's heartbeat is lost
        self._commanding = asyncio.Lock()  # one launch or operator action at a time
        self._requests: asyncio.Queue[ActionRequest] = asyncio.Queue()
        self._seen: frozenset[tuple[float, int]] = frozenset()
        self._fix: Message | None = None  # the last GLOBAL_POSITION_INT taken
        #: MAVLink messages dropped, by (message type, reason): received ones that cannot
        #: be true, setpoints not sent because the control loop came too late
        self.drops: Counter[tuple[str, str]] = Counter()
        self.drop_log = DropLog(f"vehicle {config.vehicle_id}: MAVLink", self.drops)

    # --- bus -----------------------------------------------------------------------------
    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def _set_status(self, status: str, detail: str) -> None:
        """Move to status (logged and published); nothing if it is the current one."""
        if status != self.status:
            self._event(status, detail)

    def _event(self, status: str, detail: str) -> None:
        """Log and publish a StatusEvent, also when the status stays the same."""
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

    def on_command(self, command: FormationCommand) -> None:
        if (
            self.command is not None
            and command.seq <= self.command.seq
            and command.t <= self.command.t
        ):
            return  # an older or repeated command
        self.command, self.command_time = command, self.clock()
        vid = self.config.vehicle_id
        if vid in command.members or (command.leader == vid and command.members):
            self.joined = True  # taken into the formation: no more staging
        self._commanded.set()

    def on_action(self, request: ActionRequest) -> None:
        self._requests.put_nowait(request)

    # --- vehicle ---------------------------------------------------------------------------
    def _drop(self, msg: Message, exc: ValueError) -> None:
        """Count a dropped message under its type and the reason (the error up to ":")."""
        self.drops[(msg.get_type(), str(exc).partition(":")[0])] += 1

    def _on_position(self, msg: Message) -> None:
        """GLOBAL_POSITION_INT -> the own state (mission frame). A position no vehicle can be
        at (`mission_position`) or a speed over the bus's MAX_SPEED is dropped and counted
        in `drops`: the agent goes on from its last good state (and holds once it is older
        than the failsafe's t_position)."""
        fix = GlobalPosition.from_message(msg)
        v = fix.velocity_enu
        try:
            p = mission_position(fix.lat_deg, fix.lon_deg, fix.alt_amsl_m, self.config.origin)
            if math.hypot(*v) > MAX_SPEED:
                raise ValueError("too fast")
        except ValueError as exc:
            self._drop(msg, exc)
            return
        self._fix = msg
        self.own = OwnState(
            id=self.config.vehicle_id,
            t=self.clock(),
            p=(float(p[0]), float(p[1]), float(p[2])),
            v=v,
        )

    def _on_camera(self, msg: Message) -> None:
        """CAMERA_TRACKING_GEO_STATUS -> an Observation on the bus: position (mission frame,
        m), h_acc (m, 1 sigma), velocity (ENU m/s) with vel_acc when both are finite. One
        that is not active or not valid is dropped and counted in `drops`."""
        has_velocity = all(math.isfinite(x) for x in (msg.vel_n, msg.vel_e, msg.vel_acc))
        try:
            if msg.tracking_status != mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE:
                raise ValueError("not active")
            lat, lon = degrees_of_e7(msg.lat), degrees_of_e7(msg.lon)
            p = mission_position(lat, lon, msg.alt, self.config.origin)  # alt: m AMSL
            observation = Observation(
                observer=self.config.vehicle_id,
                t=self.clock(),
                seq=self._next_seq(),
                p=(float(p[0]), float(p[1])),
                h_acc=float(msg.h_acc),
                v=enu_of(float(msg.vel_n), float(msg.vel_e), 0.0)[:2] if has_velocity else None,
                vel_acc=float(msg.vel_acc) if has_velocity else None,
                dist=float(msg.dist) if math.isfinite(msg.dist) and msg.dist >= 0 else None,
            )
        except ValueError as exc:
            self._drop(msg, exc)
            return
        key = keys.vehicle(self.config.mission, self.config.vehicle_id, "observation")
        self.bus.publish(key, observation)

    def _on_text(self, msg: Message) -> None:
        """STATUSTEXT (pre-arm failures, EKF, failsafes): kept for refusals' reasons and
        relayed as a status event "autopilot SEVERITY: text" (a repeat at most every
        TEXT_REPEAT s). A text longer than one message comes in chunks of one `id` (MAVLink
        2), the last one shorter than TEXT_CHUNK characters: relayed once whole."""
        part = str(msg.text).rstrip("\x00")
        chunked = getattr(msg, "id", 0) != 0
        if chunked:
            self._chunks.setdefault(msg.id, []).append(part)
            if len(part) >= TEXT_CHUNK:
                return  # more to come
            part = "".join(self._chunks.pop(msg.id))
        text = part.strip()
        if not text:
            return
        severity = mavlink.enums["MAV_SEVERITY"].get(msg.severity)
        name = severity.name.removeprefix("MAV_SEVERITY_") if severity else str(msg.severity)
        now = clock().monotonic()
        repeat = any(t > now - TEXT_REPEAT and said == text for t, said in self._texts)
        self._texts.append((now, text))
        if not repeat:
            self._event(self.status, f"autopilot {name}: {text}")

    def _said_since(self, since: float) -> str:
        """The autopilot's messages since `since` (monotonic s), as "; autopilot said: ..."."""
        texts = [text for t, text in self._texts if t >= since][-TEXTS_QUOTED:]
        return f"; autopilot said: {' | '.join(texts)}" if texts else ""

    def _publish_state(self, autopilot: Autopilot, link: MavlinkLink) -> None:
        if self.own is None or link.heartbeat is None:
            return
        lost, received = link.sequence_counts()
        battery = link.last.get("SYS_STATUS")
        remaining = (
            None
            if battery is None or not 0 <= battery.battery_remaining <= 100  # -1: unknown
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
            armed=autopilot.armed(),
            status=self.status,
            battery=remaining,
            missed=self.drops[(SETPOINT, "late")],
            mavlink_lost=lost,
            mavlink_received=received,
        )
        self.neighbours[state.id] = state  # the process's own agents see it at once
        self.bus.publish(keys.vehicle(self.config.mission, self.config.vehicle_id, "state"), state)

    # --- link sessions ---------------------------------------------------------------------
    async def _open(self, stop: asyncio.Event) -> MavlinkLink | None:
        """A newly opened link, retried while the connection is refused: for connect_timeout
        s the first time (then TimeoutError with the reason), without end after a link loss
        (a restarting autopilot); None if stopped."""
        link, url = MavlinkLink(self.config.link), self.config.link.url
        give_up = clock().monotonic() + self.config.connect_timeout if self._link is None else None
        while not stop.is_set():
            try:
                await link.open()
            except OSError as exc:
                reason = exc.strerror or str(exc)
                if give_up is not None and clock().monotonic() >= give_up:
                    wait = f"{self.config.connect_timeout:g} s"
                    raise TimeoutError(f"no autopilot on {url} in {wait}: {reason}") from None
                if self.status != "link-lost":
                    self._set_status("connecting", f"{url}: {reason}")
                with contextlib.suppress(TimeoutError):
                    await clock().wait_for(stop.wait(), RECONNECT_DELAY)
                continue
            link.subscribe("GLOBAL_POSITION_INT", self._on_position)
            link.subscribe("CAMERA_TRACKING_GEO_STATUS", self._on_camera)
            link.subscribe("STATUSTEXT", self._on_text)
            return link
        return None

    async def _heartbeat(
        self, link: MavlinkLink, timeout: float, stop: asyncio.Event
    ) -> Message | None:
        """The autopilot's heartbeat: the latest if fresh, else the next (None after timeout
        s, or at once when stop is set). The link keeps `heartbeat` to the target
        autopilot's own."""
        if link.heartbeat_age() <= self.config.failsafe.heartbeat_timeout:
            return link.heartbeat
        async with asyncio.TaskGroup() as tasks:
            beat = tasks.create_task(
                link.wait_message("HEARTBEAT", timeout, lambda m: m is link.heartbeat)
            )
            stopped = tasks.create_task(stop.wait())
            await asyncio.wait((beat, stopped), return_when=asyncio.FIRST_COMPLETED)
            beat.cancel()
            stopped.cancel()
        return None if beat.cancelled() else beat.result()

    async def _connect(self, link: MavlinkLink, heartbeat: Message) -> tuple[Autopilot, Message]:
        """The autopilot's profile, its streams asked for, and its first valid position
        (taken by `_on_position`, subscribed to since the link opened)."""
        if self.config.autopilot == "auto":
            profile = Autopilot.for_heartbeat(heartbeat)
        else:
            profile = Autopilot.named(self.config.autopilot)
        autopilot = profile(link)
        results = await autopilot.request_streams(self._streams(autopilot))
        log.info("vehicle %d: %s, streams %s", self.config.vehicle_id, profile.name, results)
        position = await link.wait_message(
            "GLOBAL_POSITION_INT", self.config.connect_timeout, lambda m: m is self._fix
        )
        if position is None:
            raise TimeoutError(
                "no valid GLOBAL_POSITION_INT: the position estimate is not streaming"
            )
        return autopilot, position

    def _position_rate(self) -> float:
        """The position's rate asked for (Hz): STREAMS', or the control rate if higher."""
        return max(STREAMS[POSITION], self.config.rate)

    def _streams(self, autopilot: Autopilot) -> dict[int, float]:
        """The telemetry asked of the autopilot (message id -> Hz): the streams its profile
        turns down (`Autopilot.quieted`), STREAMS, the position at `_position_rate`."""
        return {**autopilot.quieted, **STREAMS, POSITION: self._position_rate()}

    async def _watch_streams(self, link: MavlinkLink) -> None:
        """Window by window while the vehicle is taken over: the position stream asked for
        again while it is starved (`RateWatch`), which is said once until it is back."""
        kind, wanted = "GLOBAL_POSITION_INT", self._position_rate()
        watch = RateWatch(wanted)
        while True:
            await clock().sleep(watch.window)
            autopilot = self._autopilot
            if autopilot is None:  # not taken over (yet): its streams not asked for
                watch.restart()
                continue
            verdict = watch.measure(clock().monotonic(), link.received[kind])
            if verdict is None:
                continue
            rate = f"{kind} at {watch.rate:.1f} Hz, wanted {wanted:g}"
            if verdict is Verdict.BACK:
                log.info("vehicle %d: %s again", self.config.vehicle_id, rate)
                continue
            if verdict is Verdict.FELL:
                self._event(self.status, f"{rate}: asked again")
            await autopilot.request_streams(self._streams(autopilot))
            watch.restart(clock().monotonic(), link.received[kind])

    async def _session(self, link: MavlinkLink, heartbeat: Message, stop: asyncio.Event) -> bool:
        """Fly over a link from a heartbeat until stop (False) or until the heartbeat is lost
        (True): take the vehicle over, act on operator requests meanwhile."""
        self._lost.clear()
        async with asyncio.TaskGroup() as tasks:
            work = [
                tasks.create_task(self._take_over(link, heartbeat)),
                tasks.create_task(self._serve_requests()),
                tasks.create_task(self._watch_streams(link)),
            ]
            ends = [tasks.create_task(self._lost.wait()), tasks.create_task(stop.wait())]
            await asyncio.wait(ends, return_when=asyncio.FIRST_COMPLETED)
            for task in (*work, *ends):
                task.cancel()
        self._autopilot = None  # the control loop pauses until the next session
        return self._lost.is_set() and not stop.is_set()

    async def _take_over(self, link: MavlinkLink, heartbeat: Message) -> None:
        """Connect, then launch, resume or wait, as `after_reconnect` says for the phase the
        agent was in (the first time: wait on the ground). Operator requests wait for it."""
        async with self._commanding:
            plan = await self._resume(link, heartbeat)
        if plan is Resume.WAIT and self._auto_launch:
            await self._commanded.wait()
            async with self._commanding:
                autopilot = self._autopilot
                if self._auto_launch and self.phase is Phase.GROUND and autopilot is not None:
                    await self._launch(autopilot, link, "first formation command")

    async def _resume(self, link: MavlinkLink, heartbeat: Message) -> Resume | None:
        """Connect and take the vehicle over; the plan, None if the vehicle went away again."""
        first = self._link is None
        try:
            autopilot, position = await self._connect(link, heartbeat)
        except TimeoutError as exc:
            if first:
                raise
            self._event("link-lost", f"vehicle back, but {exc}")
            self._lost.set()
            return None
        armed = autopilot.armed(heartbeat)
        height = GlobalPosition.from_message(position).relative_alt_m
        airborne = armed and height > AIRBORNE_HEIGHT
        plan = after_reconnect(self.phase, armed, airborne)
        state = f"{autopilot.name} {autopilot.mode_name(heartbeat)}, " + (
            "in the air" if airborne else f"on the ground {'armed' if armed else 'disarmed'}"
        )
        self._streaming_since, self._obeyed_since = None, None
        self._prestreamed.clear()
        self.phase = PHASE_OF[plan]
        self._link, self._autopilot = link, autopilot  # the control loop streams from here
        if plan is Resume.WAIT:
            self._set_status("ready", f"{state}, position estimate streaming")
        elif plan is Resume.LAUNCH:
            self._event("ready", f"vehicle back, {state}: launching again")
            await self._launch(autopilot, link, "vehicle back on the ground")
        elif plan is Resume.RESUME:
            self._event("flying", f"vehicle back, {state}: resuming")
            result = MAV_RESULT_ACCEPTED
            if not autopilot.in_offboard(heartbeat):
                await clock().wait_for(self._prestreamed.wait(), self.config.connect_timeout)
                result = await autopilot.enter_offboard()
                self._event(self.status, f"back into setpoint flight: {result_name(result)}")
            if result == MAV_RESULT_ACCEPTED:
                self._obeyed_since = clock().monotonic()
        else:
            self._event("landing", f"vehicle back, {state}: the autopilot goes on landing")
        return plan

    async def _launch(self, autopilot: Autopilot, link: MavlinkLink, why: str) -> int:
        """Arm, then the autopilot's own way into setpoint flight, while setpoints stream.
        Returns the first refusing MAV_RESULT (back on the ground) or MAV_RESULT_ACCEPTED."""
        self.phase, self._auto_launch, self._obeyed_since = Phase.LAUNCHING, False, None
        started = clock().monotonic()
        self._set_status("taking-off", f"{why}: {UNDER_WAY}")
        result = await autopilot.arm_when_ready(self.config.arm_timeout)
        stage = "arming"
        if result == MAV_RESULT_ACCEPTED:
            stage = "launch"
            if autopilot.idle_stream:
                await clock().wait_for(self._prestreamed.wait(), self.config.connect_timeout)
            for _ in range(LAUNCH_ATTEMPTS):
                result = await autopilot.launch(self.config.takeoff_altitude)
                if result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
                    break
                await link.wait_message("HEARTBEAT", 2.0)  # not yet: try again a beat later
        if result != MAV_RESULT_ACCEPTED:
            self.phase = Phase.GROUND
            reason = f"{result_name(result)}{self._said_since(started)}"
            self._event("ready", f"{why}: {stage} {REFUSED}, {reason}")
            return result
        self.phase, self._launched = Phase.FLYING, self.clock()
        self._obeyed_since = clock().monotonic()
        self._event(self.status, f"{why}: launched, {result_name(result)}")
        return result

    async def _land(self, autopilot: Autopilot, action: Action, why: str, keep: bool) -> None:
        """The autopilot's LAND or RTL; setpoints stop. A refused command is reported; the
        agent then flies on if `keep`, else sends no more setpoints (the failsafe's last word)."""
        self.phase = Phase.LANDING
        result = await (autopilot.land() if action is Action.LAND else autopilot.rtl())
        if result == MAV_RESULT_ACCEPTED:
            self._held = False
            self._event("landing", f"{why}: {action} {result_name(result)}")
        else:
            self.phase = Phase.FLYING if keep else Phase.LANDING
            self._event(self.status, f"{why}: {action} {REFUSED}, {result_name(result)}")

    def _failsafe_landing(self, autopilot: Autopilot, action: Action, reason: str) -> None:
        """The failsafe's LAND or RTL (`_land`, no setpoints from now on), under way while
        the control loop steps the process's other agents."""
        self.phase = Phase.LANDING
        landing = asyncio.ensure_future(self._land(autopilot, action, f"failsafe: {reason}", False))
        self._landings.add(landing)
        landing.add_done_callback(self._landed)

    def _landed(self, landing: asyncio.Task[None]) -> None:
        self._landings.discard(landing)
        if not landing.cancelled() and (exc := landing.exception()) is not None:
            log.error("vehicle %d: failsafe landing failed: %s", self.config.vehicle_id, exc)
            self._event(self.status, f"failsafe landing failed: {exc}")

    # --- operator actions ------------------------------------------------------------------
    async def _serve_requests(self) -> None:
        while True:
            request = await self._requests.get()
            async with self._commanding:
                await self._act(request)

    async def _act(self, request: ActionRequest) -> None:
        """Act on one request (once, if it is fresh and for this agent); report the outcome."""
        now = self.clock()
        why_not = screen(request, self.config.vehicle_id, now, self._seen)
        if why_not is not None:
            log.debug("vehicle %d: %s ignored: %s", self.config.vehicle_id, request.action, why_not)
            return
        self._seen = remember(self._seen, request, now)
        autopilot, link = self._autopilot, self._link
        who = f"{request.action} from {request.origin or 'an operator'}"
        response = respond(request.action, self.phase)
        if autopilot is None or link is None:
            self._event(self.status, f"{who}: {REFUSED}, no vehicle link")
        elif response.step is Step.REFUSE:
            self._event(self.status, f"{who}: {REFUSED}, {response.reason}")
        elif response.step is Step.LAUNCH:
            await self._launch(autopilot, link, who)
        elif response.step in (Step.FLY, Step.HOLD):
            self._held = response.step is Step.HOLD
            self._event(self.status, f"{who}: accepted")
            self._nudge()
        else:
            action = Action.LAND if response.step is Step.LAND else Action.RTL
            await self._land(autopilot, action, who, keep=True)

    # --- control ---------------------------------------------------------------------------
    def _hold_velocity(self, own: OwnState) -> np.ndarray:
        """Zero velocity, through the envelope (a vehicle below the floor still climbs)."""
        safe = apply_envelope(np.array([own.p]), np.zeros((1, 3)), self.config.control.envelope)
        return np.asarray(safe.v[0])

    def prepare(self) -> Pending | None:
        """The first part of one control step: the failsafe decision, and the actions that
        need no formation setpoint (holding, landing, the failsafe's land or RTL, nothing
        while a take-off must not be cancelled), done here; None then. Else what the
        formation setpoint needs (`Pending`): the stepper (`vehicle_link.stepping`)
        computes it, with those of the process's other agents, and hands it to `finish`."""
        autopilot, link = self._autopilot, self._link
        if autopilot is None or link is None or self.own is None:
            return None
        now = self.clock()
        age = link.heartbeat_age()
        self.decision = decide(
            now,
            self.command_time,
            None if age == float("inf") else now - age,
            self.config.failsafe,
            held=self._held,
            launched=self._launched,
            last_position=self.own.t,
        )
        if self.decision.action is Action.LINK_LOST:
            self._set_status(self.decision.status, self.decision.reason)
            self._lost.set()
            return None
        if self.phase is Phase.LANDING:
            if link.heartbeat is not None and not is_armed(link.heartbeat):
                self.phase = Phase.GROUND
                self._set_status("landed", f"{autopilot.mode_name(link.heartbeat)}, disarmed")
            self._publish_state(autopilot, link)
            return None  # the autopilot flies its own landing: no setpoints
        # the last reported position, carried forward to now with the reported velocity
        lag = min(max(now - self.own.t, 0.0), self.config.control.max_extrapolation)
        p_now = np.add(self.own.p, np.multiply(self.own.v, lag))
        own = OwnState(self.own.id, now, (p_now[0], p_now[1], p_now[2]), self.own.v)
        if self.phase is Phase.FLYING and self._follows(autopilot, link):
            action = self.decision.action
            staging = (
                action is Action.FORMATION
                and not self.joined
                and self.config.control.station is not None
            )
            if staging:
                self._set_status(STAGING, "flying to the start position")
            else:
                self._set_status(self.decision.status, self.decision.reason)
            if action in (Action.LAND, Action.RTL):
                self._failsafe_landing(autopilot, action, self.decision.reason)
                self._publish_state(autopilot, link)
                return None
            if not staging:
                self._station = None
            if action is Action.FORMATION and self.command is not None:
                integral = self._station_integral(own) if staging else None
                params = self.config.control
                centre = row_centre(own, self.command, self.neighbours, params, integral)
                return Pending(FleetRow(own, centre, self._turn), self.command, integral)
        elif not autopilot.idle_stream:
            self._publish_state(autopilot, link)
            return None  # nothing it would follow now, or a setpoint that cancels its take-off
        self._send(self._hold_velocity(own), None, None)
        self._publish_state(autopilot, link)
        return None

    def finish(self, pending: Pending, out: Command, swarm: Swarm) -> None:
        """The rest of a step `prepare` left pending: its formation setpoint `out` (one row)
        sent, computed over `swarm` (the agent's row `swarm.n`), anchored where the
        mission's vehicle takes position setpoints. The state is the caller's to publish
        (`publish_state`), once every agent of the step has sent its setpoint."""
        own, integral = pending.row.own, pending.integral
        self._turn = out.turn
        v, a = out.v[0], out.a[0]
        if integral is not None:
            at = self._held_station(own, swarm, out.steered, integral)
            if at is not None:  # the autopilot holds the start position itself
                v, a = np.zeros(3), np.zeros(3)
        else:
            at = self._anchored(own, swarm, v, out.steered)
        self._send(v, a, at)

    def publish_state(self) -> None:
        """Publish the vehicle's state on the bus (after `finish`: its caller's)."""
        if self._autopilot is not None and self._link is not None:
            self._publish_state(self._autopilot, self._link)

    def _send(
        self, v: np.ndarray, a: np.ndarray | None, at: tuple[float, float, float] | None
    ) -> None:
        """Stream one setpoint (velocity v m/s, feed-forward a m/s², position `at`)."""
        autopilot, link = self._autopilot, self._link
        if autopilot is None or link is None:
            return  # the session ended while the step was pending
        if at is None:
            self._reference = None
        autopilot.send_velocity(v, a, at)
        self.setpoints_sent += 1
        if self._streaming_since is None:
            self._streaming_since = clock().monotonic()
        if clock().monotonic() - self._streaming_since >= autopilot.prestream:
            self._prestreamed.set()

    def _anchored(
        self, own: OwnState, swarm: Swarm, v: np.ndarray, steered: NDArray[np.bool_]
    ) -> tuple[float, float, float] | None:
        """The position this formation setpoint v goes with (`anchored_reference`,
        `released`; swarm: the step's, the agent's row swarm.n), as latitude, longitude
        (deg) and altitude (m AMSL); None where the mission's vehicle takes velocity
        setpoints alone."""
        params = self.config.control
        if params.anchor is None:
            return None
        here = swarm.p[swarm.n : swarm.n + 1]
        reference = here[0]
        if self._reference is not None:
            previous, since, sent = self._reference
            reference = anchored_reference(previous, here[0], sent, own.t - since, params.anchor)
        reference = released(reference[None, :], here, v[None, :], steered, self._clips(swarm))[0]
        self._reference = (reference, own.t, v)
        return self._geodetic(reference)

    def _held_station(
        self,
        own: OwnState,
        swarm: Swarm,
        steered: NDArray[np.bool_],
        integral: np.ndarray,
    ) -> tuple[float, float, float] | None:
        """Staging: the position that holds the start position (`station_reference` of the
        hold's integral), sent with no velocity, as latitude, longitude (deg) and altitude
        (m AMSL); where the mission's vehicle takes position setpoints, it is within the
        anchor's reach (`within_reach`) and the autopilot's flight to it needs no release
        (`must_release`: steered, or out of the envelope). Else None: the staging velocity
        setpoint flies alone."""
        params = self.config.control
        if params.anchor is None or params.station is None:
            return None
        p, station = swarm.p[swarm.n : swarm.n + 1], np.array(params.station)[None, :]
        reference = station_reference(station, integral)
        if (
            not within_reach(p, station, params.anchor)[0]
            or must_release(reference, p, np.zeros((1, 3)), steered, self._clips(swarm))[0]
        ):
            return None
        self._reference = (reference[0], own.t, np.zeros(3))  # the formation's anchor starts here
        return self._geodetic(reference[0])

    def _clips(self, swarm: Swarm) -> Callable[[np.ndarray], np.ndarray]:
        """Which of this vehicle's velocities (1, 3) m/s the envelope would change, among
        the step's swarm (its row swarm.n)."""
        envelope = self.config.control.envelope
        return lambda v: np.any(
            apply_envelope_row(swarm.p, swarm.n, v, envelope, swarm.u).clipped, axis=1
        )

    def _geodetic(self, p: np.ndarray) -> tuple[float, float, float]:
        """A mission-frame position (3,) m as latitude, longitude (deg), altitude (m AMSL)."""
        lat, lon, alt = enu_to_geodetic(p[None, :], self.config.origin)
        return float(lat[0]), float(lon[0]), float(alt[0])

    def _station_integral(self, own: OwnState) -> np.ndarray:
        """The staging hold's integral (1, 3) m·s (`station_integral`), summed up to own.t
        over the ticks since staging began."""
        station = self.config.control.station
        assert station is not None
        if self._station is None:
            self._station = (own.t, np.zeros((1, 3)))
        since, integral = self._station
        dt = min(max(own.t - since, 0.0), 1.0)
        integral = station_integral(integral, np.array(own.p), np.array(station), dt)
        self._station = (own.t, integral)
        return integral

    def _follows(self, autopilot: Autopilot, link: MavlinkLink) -> bool:
        """Flying: whether the vehicle still flies the agent's setpoints, judged on the
        heartbeats since it entered setpoint flight at the agent's word (while it is being
        taken over again: yes). A disarm the agent did not ask for puts the agent on the
        ground ("landed"); another mode (a pilot, the autopilot's failsafe) is "override"
        until the vehicle is back in the setpoint mode."""
        since, beat, heard = self._obeyed_since, link.heartbeat, link.last_heartbeat
        if since is None or beat is None or heard is None or heard <= since:
            return True
        mode = autopilot.mode_name(beat)
        if not autopilot.armed(beat):
            self.phase, self._obeyed_since = Phase.GROUND, None
            self._set_status("landed", f"{mode}, disarmed by the autopilot in flight")
            return False
        if not autopilot.in_offboard(beat):
            self._set_status("override", f"{mode}: the autopilot flies the vehicle, not the agent")
            return False
        return True

    async def stalled(self, gap: float) -> None:
        """Report a stall of the control loop (gap: s since the last step began) while the
        vehicle flies on setpoints, with what its autopilot does when they stop. (The one
        step that waits, for a failsafe landing's command, leaves the agent landing.) Then
        let the link catch up (its reader was stopped too, its backlog comes at once): the
        next position, at most CATCH_UP s (longer would stop the setpoints longer), and
        after a stall as long as the heartbeat timeout the next heartbeat, at most that
        long, so that the failsafe takes the agent's own stall neither for a lost position
        nor for a lost link. What the autopilot did meanwhile (another mode, a disarm) its
        heartbeats tell `_follows`."""
        autopilot, link = self._autopilot, self._link
        if autopilot is None or link is None or self.phase is not Phase.FLYING:
            return
        name, timeout, then = autopilot.setpoint_timeout
        detail = f"no setpoints meanwhile; after {name} ({timeout:g} s by default) it {then}"
        self._event(self.status, f"agent stalled {gap:.1f} s (late control loop): {detail}")
        await link.wait_message("GLOBAL_POSITION_INT", CATCH_UP)
        wait = self.config.failsafe.heartbeat_timeout
        if link.heartbeat_age() > wait:
            await link.wait_message("HEARTBEAT", wait)

    async def run(self, stop: asyncio.Event) -> None:
        """Connect, wait on the ground for the launch (the first formation command, or an
        arm-takeoff request), fly the formation and act on operator requests until stop is
        set; reconnect and take the vehicle over again whenever its link is lost."""
        mission, vid = self.config.mission, self.config.vehicle_id
        presence = keys.vehicle_presence(mission, vid)
        await self._refuse_a_second_agent(presence)
        feed = self._feed or MissionFeed(self.bus, mission)
        self.neighbours = feed.states
        feed.agents[vid] = self
        self._nudge = feed.stepper.wake
        self.bus.declare_presence(presence)
        try:
            async with (
                feed.stepper.stepping(self.config.rate, stop),
                asyncio.TaskGroup() as tasks,
            ):
                tasks.create_task(feed.stepper.watch())
                await self._supervise(stop)
        finally:
            del feed.agents[vid]
            for landing in self._landings:
                landing.cancel()
            await asyncio.gather(*self._landings, return_exceptions=True)
            self.drop_log.flush()
            feed.drop_log.flush()
        self._set_status("stopped", "agent stopped")

    async def _refuse_a_second_agent(self, presence: str) -> None:
        """RuntimeError if another agent already flies this vehicle on the bus (its presence
        token is alive). A previous agent that has just ended can take a moment to leave:
        its token is asked for again after PREVIOUS_AGENT_LEAVES s."""
        if not await self.bus.alive(presence):
            return
        await clock().sleep(PREVIOUS_AGENT_LEAVES)
        if await self.bus.alive(presence):
            vid = self.config.vehicle_id
            raise RuntimeError(
                f"another agent already flies vehicle {vid} on this bus (its presence "
                f"{presence} is alive): stop it first, or check --id"
            )

    async def _supervise(self, stop: asyncio.Event) -> None:
        """Link sessions, one after the other: open the link, wait for the heartbeat, fly;
        when the heartbeat is lost, reopen a stream link or keep waiting on a datagram one."""
        url = self.config.link.url
        keep = url.startswith(DATAGRAM_PREFIXES)
        while (link := await self._open(stop)) is not None:
            try:
                while not stop.is_set():
                    first = self._link is None
                    if first:
                        self._set_status("connecting", f"waiting for a heartbeat on {url}")
                    heartbeat = await self._heartbeat(link, self.config.connect_timeout, stop)
                    if stop.is_set():
                        break
                    if heartbeat is None and first:
                        raise TimeoutError(f"no autopilot heartbeat on {url}")
                    if heartbeat is None or not await self._session(link, heartbeat, stop):
                        break
                    if not keep:
                        break
            finally:
                await link.close()
            if stop.is_set():
                return
