"""Headless simulation of a scenario: the laws, the centre guidance and the point-mass
vehicles in one loop, no transport, faster than real time.

Timing mirrors the networked system: the ground station's centre command and every agent's
setpoint are recomputed at `formation.setpoint_rate` and held between updates (zero-order
hold), while the vehicle physics runs at the simulation step dt. The target estimate is the
ground truth here; the seed drives the vehicle model's wind gusts (none in the reference
scenarios, which are deterministic).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from numpy.typing import NDArray

from gcs.trajectories import Trajectory
from sim_vehicle.dynamics import DelayLine, gust_step
from sim_vehicle.dynamics import step as vehicle_step
from vehicle_link.control import AUTOPILOT_POSITION_GAIN, anchored_reference, released
from vehicle_link.laws.checks import require_nonnegative
from vehicle_link.laws.command_law import Command, velocity_command
from vehicle_link.laws.envelope import Clip, Envelope, apply_envelope
from vehicle_link.laws.guidance import centre_step, motion_ahead
from vehicle_link.mission.schema import Scenario

Progress = Callable[[float], None]


@dataclass(frozen=True)
class SimOptions:
    """duration: simulated seconds (None: the scenario's); dt: largest physics step (s),
    shortened where needed so that a whole number of steps fills each control period; seed:
    random seed of the stochastic parts (recorded; the laws themselves are deterministic)."""

    duration: float | None = None
    dt: float = 0.02
    seed: int = 0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt: must be a finite number > 0, got {self.dt!r}")
        if self.duration is not None and not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration: must be a finite number > 0, got {self.duration!r}")
        require_nonnegative(self, "seed")


def _enveloped(
    p: NDArray[np.float64], u: NDArray[np.float64], envelope: Envelope, v: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """The rows of velocity setpoints v (N, 3) the envelope would change."""
    rows: NDArray[np.bool_] = np.any(apply_envelope(p, v, envelope, u).clipped, axis=1)
    return rows


def _clip_bits(clipped: NDArray[np.bool_]) -> NDArray[np.int64]:
    """The envelope flags (..., len(Clip)) as bits, bit i = Clip(i)."""
    weights = 1 << np.arange(len(Clip))
    return np.asarray(clipped.astype(np.int64) @ weights)


def simulate(
    scenario: Scenario, options: SimOptions, progress: Progress | None = None
) -> Trajectory:
    """Run the scenario and return the trajectory sampled at every control update."""
    duration = options.duration if options.duration is not None else scenario.duration
    control_period = 1.0 / scenario.formation.setpoint_rate
    substeps = max(1, int(np.ceil(control_period / options.dt - 1e-9)))
    dt = control_period / substeps
    n_updates = int(np.floor(duration / control_period + 1e-9))

    laws = scenario.law_set()
    guidance = scenario.guidance
    delay = scenario.vehicle.delay
    late: DelayLine[Command] = DelayLine(round(delay / control_period))
    sphere = scenario.sphere_members()
    target = scenario.targets[0]
    leader = scenario.formation.leader if scenario.formation.mode == "leader" else None

    p = scenario.start_positions()
    v = np.zeros_like(p)
    a = np.zeros_like(p)
    rng = np.random.default_rng(options.seed)
    gust = np.zeros_like(p)
    windy = scenario.vehicle.wind_sigma > 0.0  # calm: no gusts to draw or add
    p_c = np.array(scenario.formation.centre_start, dtype=float)
    turn = np.zeros((scenario.n_vehicles, len(laws.obstacles)), dtype=np.int8)
    anchor = scenario.vehicle.anchor
    reference: NDArray[np.float64] | None = None

    n = scenario.n_vehicles
    rec_t = np.empty(n_updates + 1)
    rec_p, rec_v, rec_cmd = (np.empty((n_updates + 1, n, 3)) for _ in range(3))
    rec_pc, rec_pt, rec_vt = (np.empty((n_updates + 1, 3)) for _ in range(3))
    rec_clipped = np.zeros((n_updates + 1, n, len(Clip)), dtype=bool)

    for k in range(n_updates + 1):
        t = k * control_period
        p_t, v_t = target.state_at(t, scenario.terrain_height)
        if leader is not None:
            p_c = p[leader].copy()
        centre = centre_step(p_c, p_t, v_t, guidance, control_period)
        v_ff, a_ff = motion_ahead(centre.v_c, centre.a_c, scenario.vehicle.tracking_lag)
        command = velocity_command(p, p_c, v_ff, sphere, laws, turn, a_ff, v)
        turn = command.turn
        flown = command
        if anchor is not None:  # the setpoints carry a position: the autopilot's loop on it
            reference = (
                p.copy()
                if reference is None
                else anchored_reference(reference, p, rec_cmd[k - 1], control_period, anchor)
            )
            reference = released(
                reference,
                p,
                command.v,
                command.steered,
                partial(_enveloped, p, v, laws.envelope),
            )
            flown = replace(command, v=command.v + AUTOPILOT_POSITION_GAIN * (reference - p))
        answered = late.push(flown)  # what the vehicle flies now: `delay` s old

        rec_t[k], rec_pc[k], rec_pt[k], rec_vt[k] = t, p_c, p_t, v_t
        rec_p[k], rec_v[k], rec_cmd[k] = p, v, command.v
        rec_clipped[k] = command.clipped
        if k == n_updates:
            break
        for _ in range(substeps):
            if windy:
                gust = gust_step(gust, scenario.vehicle, dt, rng)
            p, v, a = vehicle_step(
                p,
                v,
                a,
                answered.v,
                scenario.vehicle,
                dt,
                scenario.terrain_height,
                answered.a,
                gust if windy else None,
            )
        if leader is None:
            p_c = centre.p_next
        if progress is not None:
            progress((k + 1) * control_period)

    obstacles = laws.obstacles
    return Trajectory(
        t=rec_t,
        p=rec_p,
        v=rec_v,
        v_cmd=rec_cmd,
        p_c=rec_pc,
        p_t=rec_pt,
        v_t=rec_vt,
        sphere=sphere,
        clips=_clip_bits(rec_clipped),
        obstacle_centres=obstacles.centres,
        obstacle_half_extents=obstacles.half_extents,
        r_a=scenario.laws.r_a,
        r_d=guidance.r_d,
        margin=scenario.avoidance.margin,
        scenario=scenario.name,
    )
