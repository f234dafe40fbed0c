"""The ground station's core loop: target fusion, membership and the formation command.

Inputs from the bus: every vehicle's state, observations and presence. At `rate` Hz, and as
soon as observations arrive (the path observation -> estimate -> command is event-driven),
it publishes the TargetEstimate and the FormationCommand. Observations that arrive together
(a camera round of the swarm) make one step, not one each (`gcs.gathering`): the step waits
until every vehicle expected in the round has reported or `gather` s after the first one,
and observations make no more than `max_rate` steps per second. The command holds the centre
(virtual, integrated here with `centre_step`, or the leader's reported position), its
velocity and acceleration from the Lyapunov field around the *estimated* target plus the
estimated target velocity, the member list, the sphere gains and the obstacles.

Staging: the formation starts once every vehicle of the mission is ready, i.e. at its start
position (within `formation.stage_tolerance`, slow) or already flying a formation (a ground
station restarted mid-run), or `formation.stage_timeout` s after the first one was, with
whoever is there. Until then the command has no members and the centre waits, so a flown run
starts where a headless one does (`vehicle_link.laws.staging`).

Membership, once started: a vehicle is a member while its presence token is alive, its state
is younger than `member_max_age` and it reports `staging`, `flying` or `holding`. Target
lost (no usable estimate): the centre holds the orbit over the last estimate, or flies the
expanding search circle around it (`gcs.search`), as the mission's
`formation.on_target_lost` says, until the track is confirmed again. The agents' status
events are kept for displays; `snapshot()` gives everything a display shows, as one
immutable record.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from estimator import Estimate, TargetTracker, TrackerConfig, TrackStatus
from gcs.alarms import Alarm, AlarmLog
from gcs.gathering import GATHER, Gathering, check_window
from gcs.search import search_radius, search_start_radius, search_step
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    STAGING,
    FormationCommand,
    Observation,
    StatusEvent,
    TargetEstimate,
    Vec3,
    VehicleState,
    bus_clock,
)
from vehicle_link.bus.zenoh_io import Bus
from vehicle_link.clock import clock
from vehicle_link.laws.checks import require_positive
from vehicle_link.laws.guidance import CentreStep, centre_step
from vehicle_link.laws.staging import held_motion, staged
from vehicle_link.mission.schema import Scenario

log = logging.getLogger(__name__)
#: Seconds of a vehicle's states whose mean says whether it holds its start position (a
#: hovering autopilot's reported position and velocity wander by 0.1 m, 0.3 m/s sample to
#: sample: PX4 SIH).
STAGED_WINDOW = 1.0
MEMBER_STATUSES = ("staging", "flying", "holding")
#: What the centre is doing: waiting for the vehicles to reach their start positions, for
#: a target, orbiting the estimate, orbiting the operator's cue (no estimate yet), holding
#: over the last estimate, flying the search pattern around it.
GUIDANCE_MODES = ("staging", "waiting", "tracking", "cued", "holding", "searching")
EVENTS_KEPT = 50
RATE_WINDOW = 20  # commands over which the command rate is measured
ALARM_PERIOD = 0.5  # s between two checks of the alarms
#: An estimate's `fused_up_to` before the tracker took any observation (observer ids >= 1).
NONE_FUSED = (0, 0)


@dataclass(frozen=True)
class StationSnapshot:
    """What the station knows at time t (bus clock, s), for displays. states: the latest
    state of every vehicle heard from, by id; present: ids with a live presence token;
    estimate: the track at the last step (None before the first step); guidance: one of
    GUIDANCE_MODES; search_radius: the search circle's radius now (m), None unless
    searching; command_rate: Hz over the last RATE_WINDOW commands, rate: the one the
    station is configured for (Hz); drops: bus payloads
    dropped, ((key, reason), count) sorted by key; events: the latest status events, oldest
    first; alarms: those active at the last check (`gcs.alarms`), by key."""

    t: float
    mission: str
    states: tuple[VehicleState, ...]
    present: frozenset[int]
    members: tuple[int, ...]
    leader: int | None
    centre: Vec3
    r_a: float
    r_d: float
    estimate: Estimate | None
    guidance: str
    search_radius: float | None
    commands_sent: int
    command_rate: float
    rate: float
    drops: tuple[tuple[tuple[str, str], int], ...]
    events: tuple[StatusEvent, ...]
    alarms: tuple[Alarm, ...] = ()

    def role(self, vid: int) -> str:
        """Vehicle vid's part: "leader", "member", "-" (present, not in the formation) or
        "gone"."""
        if vid == self.leader:
            return "leader"
        if vid in self.members:
            return "member"
        return "-" if vid in self.present else "gone"


def tracker_config(scenario: Scenario) -> TrackerConfig:
    """The target tracker's settings for a mission (its [tracking] table)."""
    return TrackerConfig(q=scenario.tracking.q)


@dataclass(frozen=True)
class StationConfig:
    """rate: command rate without observations (Hz, >= 10 per the agent's needs);
    member_max_age (s); gather: how long (s) observations arriving together are gathered
    into one step at most (`gcs.gathering`; 0: one step per observation at once, no cap);
    max_rate: the most steps per second observations make (Hz; None: the mission's
    setpoint rate, the agents' own, or `rate` if higher)."""

    scenario: Scenario
    rate: float = 10.0
    member_max_age: float = 1.0
    tracker: TrackerConfig | None = None  # None: tracker_config(scenario)
    gather: float = GATHER
    max_rate: float | None = None

    def __post_init__(self) -> None:
        require_positive(self, "rate", "member_max_age")
        check_window(self.gather, self.rate)
        if self.max_rate is not None and not (
            math.isfinite(self.max_rate) and self.max_rate >= self.rate
        ):
            raise ValueError(
                f"max_rate: must be a finite number >= rate ({self.rate:g} Hz), "
                f"got {self.max_rate!r}"
            )

    def min_gap(self) -> float:
        """The shortest time (s) between a step and the next one observations make."""
        if self.gather == 0.0:
            return 0.0
        cap = self.max_rate or max(self.scenario.formation.setpoint_rate, self.rate)
        return 1.0 / cap


class GroundStation:
    """`await GroundStation(config, bus).run(stop)` publishes until stop is set."""

    def __init__(self, config: StationConfig, bus: Bus, clock: Callable[[], float] = bus_clock):
        self.config = config
        self.bus = bus
        self.clock = clock
        self.tracker = TargetTracker(config.tracker or tracker_config(config.scenario))
        self.states: dict[int, VehicleState] = {}
        self._recent: dict[int, deque[VehicleState]] = {}
        self.present: set[int] = set()
        self.centre = np.array(config.scenario.formation.centre_start, dtype=float)
        cue = config.scenario.tracking.cue  # the operator's cue stands in for an estimate
        self.target: tuple[np.ndarray, np.ndarray] | None = (  # last usable (p_t, v_t)
            None if cue is None else (np.array(cue, dtype=float), np.zeros(2))
        )
        self._cued = cue is not None  # the target is the cue: no estimate has been usable
        self.estimate: Estimate | None = None
        self.guidance = "staging"
        self.started = False  # the formation: every vehicle staged, or the staging timeout
        self._first_ready: float | None = None
        self.events: deque[StatusEvent] = deque(maxlen=EVENTS_KEPT)
        self.commands_sent = 0
        self._command_times: deque[float] = deque(maxlen=RATE_WINDOW)
        self._search: tuple[float, float] | None = None  # (start time s, start radius m)
        self._seq = 0
        self._fused_up_to = NONE_FUSED  # (observer, seq) of the last observation submitted
        self._last_step: float | None = None
        self._wake = asyncio.Event()
        self._gathering = Gathering(config.gather)
        s = config.scenario
        self.leader = s.formation.leader + 1 if s.formation.mode == "leader" else None
        self._obstacles = tuple((*o.centre, *o.half_extents) for o in s.obstacles)
        self.alarm_log = AlarmLog(s.alarms, s.formation.setpoint_rate)

    # --- bus inputs ------------------------------------------------------------------------
    def _on_state(self, _key: str, state: VehicleState) -> None:
        self.states[state.id] = state
        if not self.started:  # the staging window: this vehicle's states of the last s
            recent = self._recent.setdefault(state.id, deque())
            recent.append(state)
            while recent and recent[0].t < state.t - STAGED_WINDOW:
                recent.popleft()

    def _on_status(self, _key: str, event: StatusEvent) -> None:
        self.events.append(event)

    def _on_presence(self, key: str, alive: bool) -> None:
        vid = keys.vehicle_id_of(key)
        if vid is None:
            return
        (self.present.add if alive else self.present.discard)(vid)
        log.info("vehicle %d %s", vid, "joined" if alive else "left")

    def _on_observation(self, _key: str, obs: Observation) -> None:
        self.tracker.submit(obs, now=self.clock())
        self._fused_up_to = (obs.observer, obs.seq)
        self._gathering.arrived(obs.observer, clock().monotonic())
        self._wake.set()

    # --- the command -----------------------------------------------------------------------
    def _flying(self, now: float) -> dict[int, VehicleState]:
        """The live, fresh vehicles that can be in a formation, by id."""
        return {
            vid: s
            for vid, s in self.states.items()
            if vid in self.present
            and now - s.t <= self.config.member_max_age
            and s.status in MEMBER_STATUSES
        }

    def members(self, now: float) -> tuple[int, ...]:
        """Vehicles in the formation now (sorted ids), the leader excluded; none before the
        formation started."""
        if not self.started:
            return ()
        return tuple(sorted(vid for vid in self._flying(now) if vid != self.leader))

    def _held(self, vid: int) -> tuple[np.ndarray, np.ndarray]:
        """What a vehicle holds over its last STAGED_WINDOW s of states (`held_motion`):
        its mean position, and its velocity read off the positions."""
        recent = self._recent.get(vid) or deque([self.states[vid]])
        return held_motion(np.array([r.t for r in recent]), np.array([r.p for r in recent]))

    def _stage(self, now: float) -> None:
        """Start the formation once every vehicle is ready, or at the staging timeout."""
        s = self.config.scenario
        starts = s.start_positions()
        ready = {
            vid
            for vid, state in self._flying(now).items()
            if state.status != STAGING
            or not 1 <= vid <= s.n_vehicles
            or staged(*self._held(vid), starts[vid - 1], s.formation.stage_tolerance)[0]
        }
        if ready and self._first_ready is None:
            self._first_ready = now
        if set(range(1, s.n_vehicles + 1)) <= ready:
            why = "every vehicle at its start position"
        elif self._first_ready is not None and now - self._first_ready >= s.formation.stage_timeout:
            why = f"staging timeout, vehicles {sorted(ready)} ready"
        else:
            return
        self.started = True
        log.info("formation started: %s", why)

    def step(self) -> FormationCommand:
        """Fuse, compute and publish one estimate and one formation command."""
        self._gathering.close()
        now = self.clock()
        dt = 0.0 if self._last_step is None else min(max(now - self._last_step, 0.0), 1.0)
        self._last_step = now
        estimate = self.tracker.estimate_at(now)
        self.estimate = estimate
        self._seq += 1
        if estimate.usable:
            self.target = (np.asarray(estimate.position), np.asarray(estimate.velocity))
            self._cued = False
        if estimate.usable or estimate.status is TrackStatus.LOST:  # lost: said, not silent
            cov = tuple(float(x) for x in np.asarray(estimate.covariance).ravel())
            self.bus.publish(
                keys.target_estimate(self.config.scenario.name),
                TargetEstimate(
                    t=now,
                    seq=self._seq,
                    x=_vec4(estimate.state),
                    cov=cov,
                    status=str(estimate.status.value),
                    fused_up_to=self._fused_up_to,
                ),
            )
        s = self.config.scenario
        if self.leader is not None and self.leader in self.states:
            self.centre = np.asarray(self.states[self.leader].p, dtype=float)
        if not self.started:
            self._stage(now)
        v_c, a_c = np.zeros(3), np.zeros(3)  # staging: the centre waits
        if self.started:
            v_c, a_c = self._guide(now, dt, estimate.usable)
        gains = s.flown_gains()
        command = FormationCommand(
            t=now,
            seq=self._seq,
            centre=_vec3(self.centre),
            v_c=_vec3(v_c),
            a_c=_vec3(a_c),
            members=self.members(now),
            r_a=gains.r_a,
            k_s=gains.k_s,
            k_r=gains.k_r,
            saturation=gains.saturation,
            radial_scale=gains.radial_scale,
            r_cut=gains.r_cut,
            leader=self.leader,
            obstacles=self._obstacles,
        )
        self.bus.publish(keys.formation_command(s.name), command)
        self.commands_sent += 1
        self._command_times.append(now)
        return command

    def _guide(self, now: float, dt: float, usable: bool) -> tuple[np.ndarray, np.ndarray]:
        """The centre command (v_c, a_c) at now; the virtual centre first flies on from the
        previous step, dt s ago, to now (RK2)."""
        if self.target is None:
            self._set_guidance("waiting")
            return np.zeros(3), np.zeros(3)  # no target yet: the centre waits where it is
        gains = self.config.scenario.guidance
        pattern = self.config.scenario.formation.on_target_lost
        p_t, v_t = self.target
        law: Callable[[float, float], CentreStep]  # (seconds before now, step) -> CentreStep
        if usable or pattern.behaviour == "hold":
            self._set_guidance("tracking" if usable else "cued" if self._cued else "holding")
            self._search = None
            if not usable:
                v_t = np.zeros(2)  # hold the orbit over the last estimate

            def law(back: float, h: float) -> CentreStep:
                return centre_step(self.centre, p_t - v_t * back, v_t, gains, h)

        else:
            if self._search is None:
                self._search = (now, search_start_radius(self.centre, p_t, gains))
            self._set_guidance("searching")
            t0, r0 = self._search

            def law(back: float, h: float) -> CentreStep:
                return search_step(self.centre, p_t, now - t0 - back, r0, gains, pattern, h)

        if self.leader is None and dt > 0:
            self.centre = law(dt, dt).p_next
        step = law(0.0, 0.0)
        return step.v_c, step.a_c

    def _set_guidance(self, mode: str) -> None:
        if mode != self.guidance:
            p_t = self.target[0] if self.target is not None else (np.nan, np.nan)
            log.info("guidance: %s (target at %.1f, %.1f)", mode, p_t[0], p_t[1])
            self.guidance = mode

    def command_rate(self) -> float:
        """Commands per second over the last RATE_WINDOW commands (0 before two)."""
        times = self._command_times
        span = times[-1] - times[0] if len(times) >= 2 else 0.0
        return (len(times) - 1) / span if span > 0 else 0.0

    def snapshot(self) -> StationSnapshot:
        """The station's state now, for displays (cheap: nothing is recomputed but the
        member list)."""
        now = self.clock()
        s = self.config.scenario
        radius = None
        if self._search is not None and self.guidance == "searching":
            t0, r0 = self._search
            radius = search_radius(now - t0, r0, s.formation.on_target_lost)
        return StationSnapshot(
            t=now,
            mission=s.name,
            states=tuple(self.states[vid] for vid in sorted(self.states)),
            present=frozenset(self.present),
            members=self.members(now),
            leader=self.leader,
            centre=_vec3(self.centre),
            r_a=s.laws.r_a,
            r_d=s.guidance.r_d,
            estimate=self.estimate,
            guidance=self.guidance,
            search_radius=radius,
            commands_sent=self.commands_sent,
            command_rate=self.command_rate(),
            rate=self.config.rate,
            drops=tuple(sorted(self.bus.drops.items())),
            events=tuple(self.events),
            alarms=tuple(self.alarm_log.active.values()),
        )

    async def run(self, stop: asyncio.Event) -> None:
        mission = self.config.scenario.name
        self.bus.subscribe(keys.vehicle(mission, "*", "state"), VehicleState, self._on_state)
        self.bus.subscribe(
            keys.vehicle(mission, "*", "observation"), Observation, self._on_observation
        )
        self.bus.subscribe(keys.vehicle(mission, "*", "status"), StatusEvent, self._on_status)
        self.bus.watch_presence(keys.vehicle_presence(mission, "*"), self._on_presence)
        self.bus.declare_presence(keys.gcs_presence(mission))
        period, gap = 1.0 / self.config.rate, self.config.min_gap()
        checked, earliest = -math.inf, -math.inf
        while not stop.is_set():
            stepped = clock().monotonic()
            if self._gathering.opened is not None:  # a step for observations: the cap
                earliest = stepped + gap  # (a step of the rate's, without, delays none)
            self.step()
            if self.clock() - checked >= ALARM_PERIOD:
                checked = self.clock()
                self.alarm_log.update(self.snapshot())
            await self._next_step(stepped + period, earliest)

    async def _next_step(self, timer: float, earliest: float) -> None:
        """Wait for the next step (times: the clock's monotonic s): at `timer` while no
        observation comes, else once their batch is due, not before `earliest`."""
        c = clock()
        while True:
            batch = self._gathering.due()
            due = timer if math.isinf(batch) else max(batch, earliest)
            if (left := due - c.monotonic()) <= 0.0:
                return
            self._wake.clear()
            with contextlib.suppress(TimeoutError):
                await c.wait_for(self._wake.wait(), left)


def _vec3(x: np.ndarray) -> tuple[float, float, float]:
    return float(x[0]), float(x[1]), float(x[2])


def _vec4(x: np.ndarray) -> tuple[float, float, float, float]:
    return float(x[0]), float(x[1]), float(x[2]), float(x[3])
