"""The per-drone command law (SPEC §3): v_n = v_c + sat(F_s(n) + F_r(n)), then
avoidance, then the safety envelope. The headless simulator calls `velocity_command` for
the whole swarm, each networked agent `velocity_command_row`, the same laws restricted to
its own row in O(N), so their results can be compared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vehicle_link.laws.avoidance import AvoidanceParams, Obstacles, TurnState, avoidance_velocity
from vehicle_link.laws.envelope import (
    Envelope,
    EnvelopeResult,
    apply_envelope,
    apply_envelope_row,
)
from vehicle_link.laws.formation import (
    FormationGains,
    coulomb_repulsion,
    coulomb_repulsion_cutoff,
    coulomb_repulsion_row,
    saturate,
    scale_radial,
    sphere_attraction,
)
from vehicle_link.laws.neighbours import NeighbourSearch

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LawSet:
    """Everything the per-drone law needs besides the state."""

    gains: FormationGains
    avoidance: AvoidanceParams
    obstacles: Obstacles
    envelope: Envelope


@dataclass(frozen=True)
class Command:
    """v: (N, 3) safe ENU velocity setpoints (m/s); a: (N, 3) acceleration feed-forward
    (m/s^2); turn: (N, K) avoidance state; clipped: (N, len(Clip)) envelope flags;
    v_formation: (N, 3) velocities before avoidance and envelope; steered: (N,) the rows
    avoidance or the envelope changed (the formation's motion is not what they fly)."""

    v: Array
    a: Array
    turn: TurnState
    clipped: NDArray[np.bool_]
    v_formation: Array
    steered: NDArray[np.bool_]


def formation_velocity(
    p: Array,
    p_c: Array,
    v_c: Array,
    sphere: NDArray[np.bool_],
    gains: FormationGains,
    neighbours: NeighbourSearch | None = None,
) -> Array:
    """v_n = v_c + sat(F_s(n) + F_r(n)) for sphere members, v_n = v_c for the others; the
    radial part of F_s + F_r scaled by gains.radial_scale (`scale_radial`).

    p: (N, 3) positions; p_c, v_c: (3,) or (N, 3) centre position and velocity; sphere:
    (N,) mask of the drones that form the sphere (a leader flying the centre command is not
    one). Every drone repels the members, so a leader still keeps them clear. neighbours: a
    search over p the repulsion cut-off shares (`NeighbourSearch`).
    """
    p = np.asarray(p, dtype=float)
    force = sphere_attraction(p, p_c, gains.r_a, gains.k_s)
    if gains.r_cut is None:
        force += coulomb_repulsion(p, gains.k_r)
    else:
        force += coulomb_repulsion_cutoff(p, gains.k_r, gains.r_cut, neighbours)
    force = scale_radial(force, p, p_c, gains.radial_scale)
    return _centre_plus_correction(force, v_c, sphere, gains)


def formation_velocity_row(
    p: Array, n: int, p_c: Array, v_c: Array, member: bool, gains: FormationGains
) -> Array:
    """Row n of `formation_velocity` in O(N) (member: sphere[n]); returns (1, 3)."""
    p = np.asarray(p, dtype=float)
    force = sphere_attraction(p[n : n + 1], p_c, gains.r_a, gains.k_s)
    force += coulomb_repulsion_row(p, n, gains.k_r, gains.r_cut)
    force = scale_radial(force, p[n : n + 1], p_c, gains.radial_scale)
    return _centre_plus_correction(force, v_c, np.array([member]), gains)


def _centre_plus_correction(
    force: Array, v_c: Array, sphere: NDArray[np.bool_], gains: FormationGains
) -> Array:
    correction = saturate(force, gains.saturation)
    correction *= sphere[:, None]
    correction += np.asarray(v_c, dtype=float)
    return correction


def velocity_command(
    p: Array,
    p_c: Array,
    v_c: Array,
    sphere: NDArray[np.bool_],
    laws: LawSet,
    turn_prev: TurnState,
    a_c: Array | None = None,
    u: Array | None = None,
) -> Command:
    """Formation law, then tangent avoidance, then the envelope, for drones at p (N, 3)
    flying at u (N, 3) m/s (the envelope's separation stage works in each pair's mean
    frame; default at rest).

    p_c, v_c: the centre and its velocity, (3,) for every drone or (N, 3) one per drone (as
    each flies it: `vehicle_link.control.row_centre`). a_c: centre acceleration, (3,) or
    (N, 3); it is passed on as feed-forward, saturated at the envelope's max_accel, to the
    drones whose setpoint neither avoidance nor the envelope changed (for the others the
    formation's motion is not what they fly)."""
    p = np.asarray(p, dtype=float)
    neighbours = NeighbourSearch(p)  # one k-d tree for the repulsion cut-off and separation
    v_form = formation_velocity(p, p_c, v_c, sphere, laws.gains, neighbours)
    v_avoid, turn = avoidance_velocity(p, v_form, laws.obstacles, laws.avoidance, turn_prev)
    safe = apply_envelope(p, v_avoid, laws.envelope, u, neighbours)
    return _command(v_form, v_avoid, turn, safe, laws, a_c)


def velocity_command_row(
    p: Array,
    n: int,
    p_c: Array,
    v_c: Array,
    member: bool,
    laws: LawSet,
    turn_prev: TurnState,
    a_c: Array | None = None,
    u: Array | None = None,
) -> Command:
    """Row n of `velocity_command` in O(N), for an agent that needs its own setpoint only:
    member is sphere[n], turn_prev (1, K) is row n of the turn state; returns one row."""
    p = np.asarray(p, dtype=float)
    v_form = formation_velocity_row(p, n, p_c, v_c, member, laws.gains)
    own = p[n : n + 1]
    v_avoid, turn = avoidance_velocity(own, v_form, laws.obstacles, laws.avoidance, turn_prev)
    safe = apply_envelope_row(p, n, v_avoid, laws.envelope, u)
    return _command(v_form, v_avoid, turn, safe, laws, a_c)


def _command(
    v_form: Array,
    v_avoid: Array,
    turn: TurnState,
    safe: EnvelopeResult,
    laws: LawSet,
    a_c: Array | None,
) -> Command:
    """The Command of enveloped setpoints, with the centre's acceleration as feed-forward."""
    steered = safe.clipped.any(axis=1) | (v_avoid != v_form).any(axis=1)
    a = np.zeros_like(safe.v)
    if a_c is not None:
        ahead = np.broadcast_to(np.asarray(a_c, dtype=float), a.shape)
        fed = np.isfinite(ahead).all(axis=1) & ~steered
        a[fed] = saturate(ahead[fed], laws.envelope.max_accel)
    return Command(safe.v, a, turn, safe.clipped, v_form, steered)
