"""One agent's control step: from the latest formation command, its neighbours' states and
its own state to the velocity setpoint of SPEC §3 (pure functions, mission frame ENU).

The command is extrapolated to the agent's own time with the centre's velocity and
acceleration, neighbours' positions with their velocities, so that transport delay does
not show up as a lag of the formation. Neighbours older than `max_age` are ignored.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vehicle_link.bus.schema import FormationCommand, VehicleState
from vehicle_link.laws.avoidance import AvoidanceParams, Obstacles, TurnState
from vehicle_link.laws.checks import require_nonnegative, require_positive
from vehicle_link.laws.command_law import Command, LawSet, velocity_command, velocity_command_row
from vehicle_link.laws.envelope import Envelope
from vehicle_link.laws.formation import FormationGains
from vehicle_link.laws.guidance import motion_ahead
from vehicle_link.laws.staging import station_velocity

Array = NDArray[np.float64]

#: 1/s: the position loop gain an autopilot flies a position setpoint with, velocity
#: v_sp + K (p_sp - p) (PX4's MPC_XY_P is 0.95 by default, ArduCopter's PSC_POSXY_P 1; the
#: emulator's).
AUTOPILOT_POSITION_GAIN = 1.0


@dataclass(frozen=True)
class ControlParams:
    """max_age: neighbour states older than this are ignored (s); max_extrapolation: the
    command and neighbour states are extrapolated at most this far ahead (s); station: the
    vehicle's start position (mission frame, m), where it waits until the formation first
    takes it in (None: it holds where it is); lead: the vehicle's response delay (s), by
    which the centre's motion is fed forward (`motion_ahead`); anchor: the reach (m) of
    `anchored_reference` where the setpoints carry it (None: velocity only)."""

    envelope: Envelope
    avoidance: AvoidanceParams
    max_age: float = 1.0
    max_extrapolation: float = 0.5
    station: tuple[float, float, float] | None = None
    lead: float = 0.0
    anchor: float | None = None

    def __post_init__(self) -> None:
        require_positive(self, "max_age", "max_extrapolation")
        require_nonnegative(self, "lead")
        if self.anchor is not None:
            require_positive(self, "anchor")


def anchored_reference(reference: Array, p: Array, v: Array, dt: float, reach: float) -> Array:
    """Where vehicles at p (m, ENU; (3,) or (N, 3)) would be had they flown their velocity
    setpoints exactly: reference + v·dt, v (m/s) the setpoints of the last dt s. A vehicle
    whose reference would be more than `reach` m from it is re-anchored at p. Sent with
    the velocity setpoint, it lets the autopilot's own position loop take out what its
    velocity control misses."""
    here = np.asarray(p, dtype=float)
    ahead = np.asarray(reference, dtype=float) + np.asarray(v, dtype=float) * dt
    far = np.linalg.norm(ahead - here, axis=-1, keepdims=True) > reach
    return np.where(far, here, ahead)


def released(
    reference: Array,
    p: Array,
    v: Array,
    steered: NDArray[np.bool_],
    clipped: Callable[[Array], NDArray[np.bool_]],
) -> Array:
    """The reference (m, (N, 3)) with the rows re-anchored at p where `must_release`."""
    release = must_release(reference, p, v, steered, clipped)
    return np.where(release[:, None], p, reference)


def must_release(
    reference: Array,
    p: Array,
    v: Array,
    steered: NDArray[np.bool_],
    clipped: Callable[[Array], NDArray[np.bool_]],
) -> NDArray[np.bool_]:
    """Which rows of a position reference (m, (N, 3)) sent with velocity setpoints v (m/s)
    must not be sent: where the setpoint was steered (avoidance or the envelope changed
    it), or where what the autopilot flies on it, v + AUTOPILOT_POSITION_GAIN
    (reference - p), is not within the envelope (`clipped(flown)` gives the rows the
    envelope would change). A position setpoint never takes a vehicle where its velocity
    setpoint would not."""
    flown = v + AUTOPILOT_POSITION_GAIN * (reference - p)
    return np.asarray(steered | clipped(flown))


@dataclass(frozen=True)
class OwnState:
    """The agent's own vehicle: id, time t (s), position p (m) and velocity v (m/s), ENU."""

    id: int
    t: float
    p: tuple[float, float, float]
    v: tuple[float, float, float]


def centre_at(command: FormationCommand, t: float, horizon: float) -> tuple[Array, Array]:
    """Centre position and velocity at time t: p_c + v_c τ + a_c τ²/2 and v_c + a_c τ, with
    τ = t - command.t clipped to [0, horizon] s."""
    tau = min(max(t - command.t, 0.0), horizon)
    p_c, v_c, a_c = (np.asarray(x, dtype=float) for x in (command.centre, command.v_c, command.a_c))
    return p_c + v_c * tau + 0.5 * a_c * tau * tau, v_c + a_c * tau


def _command_laws(command: FormationCommand, params: ControlParams) -> LawSet:
    boxes = np.asarray(command.obstacles, dtype=float).reshape(-1, 6)
    return LawSet(
        gains=FormationGains(
            command.r_a,
            command.k_s,
            command.k_r,
            command.saturation,
            r_cut=command.r_cut,
            radial_scale=command.radial_scale,
        ),
        avoidance=params.avoidance,
        obstacles=Obstacles(boxes[:, :3], boxes[:, 3:]) if len(boxes) else Obstacles.none(),
        envelope=params.envelope,
    )


@dataclass(frozen=True)
class RowCentre:
    """What one drone's row of the law takes from the formation command, as that drone
    flies it: the centre p_c (3,) m, its velocity v_c (3,) m/s and acceleration a_c (3,)
    m/s² (fed forward by the vehicle's lead; zero for a drone outside the formation; the
    staging flight's velocity while staging), and whether it is a sphere member."""

    p_c: Array
    v_c: Array
    a_c: Array
    member: bool


def row_centre(
    own: OwnState,
    command: FormationCommand,
    neighbours: Mapping[int, VehicleState],
    params: ControlParams,
    staging: Array | None = None,
) -> RowCentre:
    """The centre the agent's row flies (`formation_setpoint` says how: the leader, a
    member, a drone outside the formation, staging with its hold's integral)."""
    t, horizon = own.t, params.max_extrapolation
    p_c, v_c = centre_at(command, t, horizon)
    is_leader = command.leader == own.id
    if command.leader is not None and not is_leader and command.leader in neighbours:
        leader = neighbours[command.leader]
        if 0.0 <= t - leader.t <= params.max_age:
            p_c = np.asarray(leader.p, dtype=float) + v_c * min(t - leader.t, horizon)
    member = own.id in command.members and not is_leader
    a_c = np.asarray(command.a_c, dtype=float)
    v_c, a_c = motion_ahead(v_c, a_c, params.lead)
    if is_leader:
        p_c = np.asarray(own.p, dtype=float)
    elif not member:
        v_c, a_c = np.zeros(3), np.zeros(3)
    if staging is not None and params.station is not None:
        v_c = station_velocity(np.asarray(own.p), np.array(params.station), staging)[0]
        a_c, member = np.zeros(3), False
    return RowCentre(p_c, v_c, a_c, member)


def _turn_row(turn_prev: TurnState, obstacles: int) -> TurnState:
    """The agent's (1, K) avoidance state, reset when the obstacle count K changed."""
    turn = np.zeros((1, obstacles), dtype=np.int8)
    if turn_prev.shape == turn.shape:
        turn[0] = turn_prev[0]
    return turn


def formation_setpoint(
    own: OwnState,
    command: FormationCommand,
    neighbours: Mapping[int, VehicleState],
    params: ControlParams,
    turn_prev: TurnState,
    staging: Array | None = None,
) -> Command:
    """The agent's setpoint: row 0 of the shared law over itself and its fresh neighbours
    (no older than `max_age`, extrapolated to own.t, at most `max_extrapolation` s ahead;
    `velocity_command_row`, O(N) in the number of neighbours): `fleet_setpoints` of a
    fleet of one. Returns a one-row Command (v, a, turn, clipped); turn_prev is the
    agent's own (1, K) avoidance state (reset when the obstacle count changes). A leader
    flies the centre command; a vehicle that is neither the leader nor in
    `command.members` holds (zero velocity) until the ground station takes it in. While
    `staging` (the formation has not taken the vehicle in yet) a vehicle with a station
    flies to it instead (`station_velocity`, `staging` its hold's integral), leader
    included. Avoiding and enveloped as always (`row_centre`).
    """
    row = FleetRow(own, row_centre(own, command, neighbours, params, staging), turn_prev)
    return fleet_setpoints([row], command, neighbours, params)[0]


@dataclass(frozen=True)
class Swarm:
    """The drones a step's law was computed over: positions p (M, 3) m and velocities u
    (M, 3) m/s, ENU, and the row n of the agent it is for."""

    p: Array
    u: Array
    n: int = 0


@dataclass(frozen=True)
class FleetRow:
    """One hosted agent's part of a fleet step: its own state (extrapolated to the step),
    the centre its row flies, and its (1, K) avoidance state."""

    own: OwnState
    centre: RowCentre
    turn_prev: TurnState


def fleet_swarm(
    owns: Sequence[OwnState], neighbours: Mapping[int, VehicleState], params: ControlParams
) -> tuple[Array, Array]:
    """Positions p (m) and velocities u (m/s), (M, 3) ENU, of the hosted drones (rows
    0..len(owns)-1, their own states) and of the other fresh neighbours (`local_swarm`'s
    rule at the first own's time), extrapolated to it."""
    hosted = {own.id for own in owns}
    t = owns[0].t
    fresh = [
        s
        for vid, s in sorted(neighbours.items())
        if vid not in hosted and 0.0 <= t - s.t <= params.max_age
    ]
    n = len(owns)
    p = np.empty((n + len(fresh), 3))
    u = np.empty_like(p)
    p[:n], u[:n] = [own.p for own in owns], [own.v for own in owns]
    if fresh:
        age = np.minimum([t - s.t for s in fresh], params.max_extrapolation)[:, None]
        u[n:] = [s.v for s in fresh]
        p[n:] = np.array([s.p for s in fresh]) + u[n:] * age
    return p, u


def fleet_setpoints(
    rows: Sequence[FleetRow],
    command: FormationCommand,
    neighbours: Mapping[int, VehicleState],
    params: ControlParams,
) -> tuple[Command, Array, Array]:
    """The setpoints of every hosted agent of one command in one whole-swarm law step
    (`velocity_command` over `fleet_swarm`; each row as its agent would fly it alone,
    `formation_setpoint`, with every hosted drone's own state instead of the one it last
    published; one agent alone: its row, `velocity_command_row`, O(M) instead of O(M²)).
    Returns the Command, whose first len(rows) rows are the agents', and the positions p
    and velocities u (M, 3) it was computed over. params: any hosted agent's (the
    envelope and the avoidance are the mission's)."""
    p, u = fleet_swarm([row.own for row in rows], neighbours, params)
    laws = _command_laws(command, params)
    if len(rows) == 1:
        (row,) = rows
        c, turn = row.centre, _turn_row(row.turn_prev, len(laws.obstacles))
        return velocity_command_row(p, 0, c.p_c, c.v_c, c.member, laws, turn, c.a_c, u), p, u
    k, n, m = len(laws.obstacles), len(rows), p.shape[0]
    p_c, v_c, a_c = np.empty((m, 3)), np.zeros((m, 3)), np.zeros((m, 3))
    p_c[:n] = [row.centre.p_c for row in rows]
    p_c[n:] = p_c[0]  # the neighbours' rows are computed, never flown
    v_c[:n] = [row.centre.v_c for row in rows]
    a_c[:n] = [row.centre.a_c for row in rows]
    sphere = np.zeros(m, dtype=bool)
    sphere[:n] = [row.centre.member for row in rows]
    turn = np.zeros((m, k), dtype=np.int8)
    for i, row in enumerate(rows):
        turn[i] = _turn_row(row.turn_prev, k)[0]
    return velocity_command(p, p_c, v_c, sphere, laws, turn, a_c, u), p, u
