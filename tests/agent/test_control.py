"""The agent's pure control step and failsafe decisions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.strategies import SETTINGS, vec
from vehicle_link.bus.schema import FormationCommand, VehicleState
from vehicle_link.control import ControlParams, OwnState, centre_at, formation_setpoint
from vehicle_link.failsafe import Action, FailsafeParams, decide
from vehicle_link.laws.avoidance import AvoidanceParams, Obstacles
from vehicle_link.laws.command_law import LawSet, velocity_command
from vehicle_link.laws.envelope import Clip, Envelope
from vehicle_link.laws.formation import FormationGains
from vehicle_link.laws.staging import station_velocity

ENV = Envelope(
    max_speed_h=10.0, max_speed_v=3.0, altitude_floor=1.0, altitude_ceiling=60.0, min_separation=0.5
)
PARAMS = ControlParams(envelope=ENV, avoidance=AvoidanceParams())


def _command(**changes: object) -> FormationCommand:
    base = dict(
        t=10.0,
        seq=1,
        centre=(0.0, 0.0, 10.0),
        v_c=(1.0, 0.0, 0.0),
        a_c=(0.0, 0.5, 0.0),
        members=(1, 2, 3, 4),
        r_a=2.0,
        k_s=5.0,
        k_r=5.0,
        saturation=3.0,
    )
    base.update(changes)
    return FormationCommand(**base)  # type: ignore[arg-type]


def _state(
    vid: int, t: float, p: tuple[float, float, float], v: tuple[float, float, float] = (0, 0, 0)
) -> VehicleState:
    return VehicleState(
        id=vid,
        t=t,
        seq=0,
        p=p,
        v=v,
        autopilot="px4",
        mode="OFFBOARD",
        armed=True,
        status="flying",
    )


def test_centre_is_extrapolated_with_velocity_and_acceleration() -> None:
    p, v = centre_at(_command(), 10.2, horizon=0.5)
    np.testing.assert_allclose(p, [0.2, 0.5 * 0.5 * 0.04, 10.0])
    np.testing.assert_allclose(v, [1.0, 0.1, 0.0])
    p_far, _ = centre_at(_command(), 99.0, horizon=0.5)  # clipped at the horizon
    np.testing.assert_allclose(p_far, [0.5, 0.0625, 10.0])


@pytest.mark.parametrize("r_cut", [None, 2.5])
def test_agent_setpoint_equals_the_shared_law_for_its_row(r_cut: float | None) -> None:
    """The networked agent computes exactly what the headless simulator computes, its own
    and its neighbours' velocities included (the separation stage's pair frames), with
    the command's gains, the repulsion's cut-off among them."""
    own = OwnState(id=1, t=10.0, p=(2.0, 0.5, 10.2), v=(0.4, -0.2, 0.0))
    others = {
        2: _state(2, 10.0, (-1.0, 1.5, 9.0), (1.0, 0.0, 0.0)),
        3: _state(3, 10.0, (0.0, -2.0, 11.0), (0.0, 2.0, -0.5)),
        4: _state(4, 10.0, (3.5, 0.5, 10.2), (-4.0, 0.0, 0.0)),  # 1.5 m away, coming at it
    }
    command = _command(r_cut=r_cut)
    cmd = formation_setpoint(own, command, others, PARAMS, np.zeros((1, 0), np.int8))
    p = np.array([own.p, *(others[k].p for k in (2, 3, 4))])
    gains = FormationGains(2.0, 5.0, 5.0, 3.0, r_cut=r_cut)
    laws = LawSet(gains, AvoidanceParams(), Obstacles.none(), ENV)
    ref = velocity_command(
        p,
        np.array([0.0, 0.0, 10.0]),
        np.array([1.0, 0.0, 0.0]),
        np.array([True, False, False, False]),
        laws,
        np.zeros((4, 0), np.int8),
        np.array([0.0, 0.5, 0.0]),
        np.array([own.v, *(others[k].v for k in (2, 3, 4))]),
    )
    assert ref.clipped[0, Clip.SEPARATION]
    np.testing.assert_allclose(cmd.v[0], ref.v[0])
    np.testing.assert_allclose(cmd.a[0], ref.a[0])
    np.testing.assert_allclose(cmd.v_formation[0], ref.v_formation[0])
    exact = formation_setpoint(own, _command(), others, PARAMS, np.zeros((1, 0), np.int8))
    assert (r_cut is None) == np.allclose(exact.v_formation[0], cmd.v_formation[0])


@given(
    vec((12, 3), 12.0),
    st.integers(0, 11),
    vec((2, 3), 10.0),
    st.lists(st.sampled_from([-1, 0, 1]), min_size=2, max_size=2),
    st.sampled_from([None, 1, 3]),
)
@SETTINGS
def test_own_row_equals_row_0_of_the_whole_neighbour_set(
    positions: np.ndarray,
    n_neighbours: int,
    boxes: np.ndarray,
    turn: list[int],
    leader: int | None,
) -> None:
    """The O(N) own-row step equals row 0 of `velocity_command` over the agent and its
    fresh neighbours, obstacles and turn state included, to 1e-9."""
    own = OwnState(id=1, t=10.0, p=tuple(positions[0]), v=(0.0, 0.0, 0.0))  # type: ignore[arg-type]
    others = {k + 2: _state(k + 2, 10.0, tuple(positions[k + 1])) for k in range(n_neighbours)}  # type: ignore[arg-type]
    obstacles = tuple((*b, 2.0, 1.5, 4.0) for b in boxes)
    command = _command(obstacles=obstacles, leader=leader, a_c=(0.0, 0.0, 0.0))
    turn_prev = np.array([turn], dtype=np.int8)
    out = formation_setpoint(own, command, others, PARAMS, turn_prev)
    p = positions[: n_neighbours + 1]
    p_c, v_c = np.array(command.centre), np.array(command.v_c)
    if leader == 1:
        p_c = p[0]
    elif leader in others:
        p_c = p[leader - 1]
    laws = LawSet(
        FormationGains(2.0, 5.0, 5.0, 3.0),
        AvoidanceParams(),
        Obstacles(boxes, np.tile([2.0, 1.5, 4.0], (2, 1))),
        ENV,
    )
    sphere = np.zeros(len(p), dtype=bool)
    sphere[0] = leader != 1
    turn_all = np.zeros((len(p), 2), dtype=np.int8)
    turn_all[0] = turn
    ref = velocity_command(p, p_c, v_c, sphere, laws, turn_all, np.zeros(3))
    np.testing.assert_allclose(out.v, ref.v[:1], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(out.turn, ref.turn[:1])
    np.testing.assert_array_equal(out.clipped, ref.clipped[:1])


def test_stale_neighbours_are_ignored() -> None:
    own = OwnState(id=1, t=10.0, p=(2.0, 0.0, 10.0), v=(0.0, 0.0, 0.0))
    near = {2: _state(2, 10.0 - 5.0, (2.1, 0.0, 10.0))}  # 5 s old, would repel strongly
    alone = formation_setpoint(own, _command(), {}, PARAMS, np.zeros((1, 0), np.int8))
    stale = formation_setpoint(own, _command(), near, PARAMS, np.zeros((1, 0), np.int8))
    np.testing.assert_allclose(stale.v, alone.v)


def test_leader_flies_the_centre_command_and_non_members_hold() -> None:
    cmd = _command(leader=5, members=(1, 2, 3, 4))
    leader = OwnState(id=5, t=10.0, p=(0.0, 0.0, 10.0), v=(0.0, 0.0, 0.0))
    out = formation_setpoint(leader, cmd, {}, PARAMS, np.zeros((1, 0), np.int8))
    np.testing.assert_allclose(out.v[0], [1.0, 0.0, 0.0])
    stranger = OwnState(id=9, t=10.0, p=(5.0, 5.0, 10.0), v=(0.0, 0.0, 0.0))
    out = formation_setpoint(stranger, _command(), {}, PARAMS, np.zeros((1, 0), np.int8))
    np.testing.assert_allclose(out.v[0], [0.0, 0.0, 0.0])


def test_obstacles_in_the_command_are_avoided_with_persistent_turn_state() -> None:
    cmd = _command(
        members=(1,),
        centre=(30.0, 0.0, 10.0),
        v_c=(0.0, 0.0, 0.0),
        a_c=(0.0, 0.0, 0.0),
        obstacles=((10.0, 0.0, 10.0, 2.0, 2.0, 5.0),),
    )
    own = OwnState(id=1, t=10.0, p=(3.0, 0.1, 10.0), v=(0.0, 0.0, 0.0))
    out = formation_setpoint(own, cmd, {}, PARAMS, np.zeros((1, 1), np.int8))
    assert out.turn.shape == (1, 1) and out.turn[0, 0] != 0
    assert abs(out.v[0, 1]) > 0.1  # deflected sideways, not straight through the box


def test_failsafe_chain() -> None:
    fs = FailsafeParams(t_cmd=1.0, t_lost=10.0, heartbeat_timeout=3.0, lost_action="rtl")
    assert decide(100.0, 99.5, 99.9, fs).action is Action.FORMATION
    held = decide(100.0, 98.5, 99.9, fs)
    assert held.action is Action.HOLD and held.status == "holding"
    assert decide(100.0, 80.0, 99.9, fs).action is Action.RTL
    assert decide(100.0, None, 99.9, fs).action is Action.RTL
    lost = decide(100.0, 99.9, 96.0, fs)
    assert lost.action is Action.LINK_LOST and "4.0 s" in lost.reason
    with pytest.raises(ValueError, match="t_lost: must exceed"):
        FailsafeParams(t_cmd=5.0, t_lost=2.0)
    with pytest.raises(ValueError, match="lost_action"):
        FailsafeParams(lost_action="explode")


def test_a_staging_vehicle_flies_to_its_station_then_flies_the_formation() -> None:
    """Before the formation takes it in, a vehicle with a station flies towards it (the
    leader too); once staging is over it flies the command; without a station it holds."""
    own = OwnState(id=1, t=10.0, p=(5.0, 0.0, 10.0), v=(0.0, 0.0, 0.0))
    params = replace(PARAMS, station=(2.0, 0.0, 10.0))
    integral = np.array([[0.0, 0.4, 0.0]])  # the hold's integral (m·s) enters the setpoint
    for command in (_command(members=()), _command(members=(), leader=1)):
        out = formation_setpoint(own, command, {}, params, np.zeros((1, 0), np.int8), integral)
        expected = station_velocity(np.array(own.p), params.station, integral)[0]
        np.testing.assert_allclose(out.v[0], expected)
        assert out.v[0, 0] < 0.0 and out.v[0, 1] > 0.0  # towards x = 2, and the integral
    member = _command(members=(1,))
    flying = formation_setpoint(own, member, {}, params, np.zeros((1, 0), np.int8), None)
    reference = formation_setpoint(own, member, {}, PARAMS, np.zeros((1, 0), np.int8))
    np.testing.assert_allclose(flying.v, reference.v)
    held = formation_setpoint(
        own, _command(members=()), {}, PARAMS, np.zeros((1, 0), np.int8), True
    )
    np.testing.assert_allclose(held.v, 0.0)
