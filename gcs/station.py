"""The ground station's core loop: target fusion, membership and the formation command.

Inputs from the bus: every vehicle's state, observations and presence. At `rate` Hz (and
right after each observation arrives, so the path observation -> estimate -> command is
event-driven) it publishes the TargetEstimate and the FormationCommand: the centre
(virtual, integrated here with `centre_step`, or the leader's reported position), its
velocity and acceleration from the Lyapunov field around the *estimated* target plus the
estimated target velocity, the member list, the sphere gains and the obstacles.

Membership: a vehicle is a member while its presence token is alive, its state is younger
than `member_max_age` and it reports `flying` or `holding`. Target lost (no usable
estimate): the centre holds over the last estimate.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from estimator import Observation as TrackObservation
from estimator import TargetTracker, TrackerConfig
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    FormationCommand,
    Observation,
    TargetEstimate,
    VehicleState,
    bus_clock,
)
from vehicle_link.bus.zenoh_io import Bus
from vehicle_link.laws.checks import require_positive
from vehicle_link.laws.guidance import centre_step
from vehicle_link.mission.schema import Scenario

log = logging.getLogger(__name__)
MEMBER_STATUSES = ("flying", "holding")


@dataclass(frozen=True)
class StationConfig:
    """rate: command rate (Hz, >= 10 per the agent's needs); member_max_age (s)."""

    scenario: Scenario
    rate: float = 10.0
    member_max_age: float = 1.0
    tracker: TrackerConfig = field(default_factory=TrackerConfig)

    def __post_init__(self) -> None:
        require_positive(self, "rate", "member_max_age")


class GroundStation:
    """`await GroundStation(config, bus).run(stop)` publishes until stop is set."""

    def __init__(self, config: StationConfig, bus: Bus, clock: Callable[[], float] = bus_clock):
        self.config = config
        self.bus = bus
        self.clock = clock
        self.tracker = TargetTracker(config.tracker)
        self.states: dict[int, VehicleState] = {}
        self.present: set[int] = set()
        self.centre = np.array(config.scenario.formation.centre_start, dtype=float)
        self.target: tuple[np.ndarray, np.ndarray] | None = None  # last usable (p_t, v_t)
        self.commands_sent = 0
        self._seq = 0
        self._last_step: float | None = None
        self._wake = asyncio.Event()
        s = config.scenario
        self.leader = s.formation.leader + 1 if s.formation.mode == "leader" else None
        self._obstacles = tuple((*o.centre, *o.half_extents) for o in s.obstacles)

    # --- bus inputs ------------------------------------------------------------------------
    def _on_state(self, _key: str, state: VehicleState) -> None:
        self.states[state.id] = state

    def _on_presence(self, key: str, alive: bool) -> None:
        vid = keys.vehicle_id_of(key)
        if vid is None:
            return
        (self.present.add if alive else self.present.discard)(vid)
        log.info("vehicle %d %s", vid, "joined" if alive else "left")

    def _on_observation(self, _key: str, obs: Observation) -> None:
        vx, vy = obs.v if obs.v is not None else (None, None)
        self.tracker.submit(
            TrackObservation(
                observer=obs.observer,
                t=obs.t,
                x=obs.p[0],
                y=obs.p[1],
                h_acc=obs.h_acc,
                vx=vx,
                vy=vy,
                vel_acc=obs.vel_acc,
            ),
            now=self.clock(),
        )
        self._wake.set()

    # --- the command -----------------------------------------------------------------------
    def members(self, now: float) -> tuple[int, ...]:
        """Vehicles in the formation now (sorted ids), the leader excluded."""
        return tuple(
            sorted(
                vid
                for vid, s in self.states.items()
                if vid in self.present
                and vid != self.leader
                and now - s.t <= self.config.member_max_age
                and s.status in MEMBER_STATUSES
            )
        )

    def step(self) -> FormationCommand:
        """Fuse, compute and publish one estimate and one formation command."""
        now = self.clock()
        dt = 0.0 if self._last_step is None else min(max(now - self._last_step, 0.0), 1.0)
        self._last_step = now
        estimate = self.tracker.estimate_at(now)
        self._seq += 1
        if estimate.usable:
            self.target = (np.asarray(estimate.position), np.asarray(estimate.velocity))
            cov = tuple(float(x) for x in np.asarray(estimate.covariance).ravel())
            self.bus.publish(
                keys.target_estimate(self.config.scenario.name),
                TargetEstimate(
                    t=now,
                    seq=self._seq,
                    x=_vec4(estimate.state),
                    cov=cov,
                    status=str(estimate.status.value),
                ),
            )
        s = self.config.scenario
        if self.leader is not None and self.leader in self.states:
            self.centre = np.asarray(self.states[self.leader].p, dtype=float)
        if self.target is None:
            v_c = a_c = np.zeros(3)  # no target yet: the centre waits where it is
        else:
            p_t, v_t = self.target
            if not estimate.usable:
                v_t = np.zeros(2)  # lost: hold the orbit over the last estimate
            if self.leader is None and dt > 0:  # the virtual centre flies on to now (RK2)
                self.centre = centre_step(self.centre, p_t - v_t * dt, v_t, s.guidance, dt).p_next
            step = centre_step(self.centre, p_t, v_t, s.guidance, 0.0)
            v_c, a_c = step.v_c, step.a_c
        command = FormationCommand(
            t=now,
            seq=self._seq,
            centre=_vec3(self.centre),
            v_c=_vec3(v_c),
            a_c=_vec3(a_c),
            members=self.members(now),
            r_a=s.laws.r_a,
            k_s=s.laws.k_s,
            k_r=s.laws.k_r,
            saturation=s.laws.saturation,
            leader=self.leader,
            obstacles=self._obstacles,
        )
        self.bus.publish(keys.formation_command(s.name), command)
        self.commands_sent += 1
        return command

    async def run(self, stop: asyncio.Event) -> None:
        mission = self.config.scenario.name
        self.bus.subscribe(keys.vehicle(mission, "*", "state"), VehicleState, self._on_state)
        self.bus.subscribe(
            keys.vehicle(mission, "*", "observation"), Observation, self._on_observation
        )
        self.bus.watch_presence(keys.vehicle_presence(mission, "*"), self._on_presence)
        self.bus.declare_presence(keys.gcs_presence(mission))
        period = 1.0 / self.config.rate
        while not stop.is_set():
            self._wake.clear()
            self.step()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), period)


def _vec3(x: np.ndarray) -> tuple[float, float, float]:
    return float(x[0]), float(x[1]), float(x[2])


def _vec4(x: np.ndarray) -> tuple[float, float, float, float]:
    return float(x[0]), float(x[1]), float(x[2]), float(x[3])
