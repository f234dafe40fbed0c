"""Unit and property tests of the elliptic-field tangent avoidance (SPEC §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tests.strategies import SETTINGS, coord
from vehicle_link.laws.avoidance import (
    AvoidanceParams,
    Obstacles,
    avoidance_velocity,
    box_signed_distance,
    ellipse_radius,
    obstacle_ellipse,
    tangent_direction,
    tangent_points,
    time_to_contact,
    turn_direction,
)

semi_axis = st.floats(0.2, 50.0)
angle = st.floats(-math.pi, math.pi)

# Scenario 3's obstacle (SPEC §5) with the default margin.
CENTRE = np.array([20.0, 20.0, 10.0])
HALF = np.array([2.0, 3.0, 3.0])
OBSTACLE = Obstacles(CENTRE[None, :], HALF[None, :])
PARAMS = AvoidanceParams(margin=0.5, lookahead=4.0, escape_speed=1.0)
AB = np.sqrt(2.0) * HALF[:2] + 0.5


@st.composite
def outside_point(draw, r_min: float = 1.001, r_max: float = 100.0):
    """(P, ab): a point at scaled radius R in [r_min, r_max] outside the ellipse ab."""
    ab = np.array([draw(semi_axis), draw(semi_axis)])
    big_r = draw(st.floats(r_min, r_max))
    theta = draw(angle)
    return ab * big_r * np.array([math.cos(theta), math.sin(theta)]), ab


def cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def min_scaled_radius_along_ray(P: np.ndarray, v: np.ndarray, ab: np.ndarray) -> float:
    """min over τ >= 0 of |(P + τ v)/ab| (closed form, independent of the law)."""
    q, w = P / ab, v / ab
    ww = float(w @ w)
    tau = 0.0 if ww == 0.0 else max(0.0, -float(q @ w) / ww)
    return float(np.linalg.norm(q + tau * w))


def step(p: np.ndarray, v: np.ndarray, turn: np.ndarray, params: AvoidanceParams = PARAMS):
    out, turn = avoidance_velocity(p[None, :], v[None, :], OBSTACLE, params, turn[None, :])
    return out[0], turn[0]


# --------------------------------------------------------------------------- ellipse


@SETTINGS
@given(
    half=hnp.arrays(np.float64, (3, 3), elements=st.floats(0.01, 100.0)),
    margin=st.floats(0.0, 5.0),
)
def test_obstacle_ellipse_axes_and_corners(half, margin):
    ab = obstacle_ellipse(half, margin)
    assert ab.shape == (3, 2)
    np.testing.assert_allclose(ab[:, 0], math.sqrt(2.0) * half[:, 0] + margin, rtol=1e-15)
    np.testing.assert_allclose(ab[:, 1], math.sqrt(2.0) * half[:, 1] + margin, rtol=1e-15)
    np.testing.assert_array_equal(obstacle_ellipse(half[:, :2], margin), ab)
    for k in range(3):
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                corner = np.array([sx * half[k, 0], sy * half[k, 1]])
                assert ellipse_radius(corner, ab[k]) <= 1.0 + 1e-12


@pytest.mark.parametrize("l1, l2", [(2.0, 3.0), (3.0, 2.0), (1.0, 1.0), (0.1, 7.0)])
def test_obstacle_ellipse_is_minimum_area_through_corner(l1, l2):
    """Among axis-aligned ellipses through (l1, l2), A = √2 l1, B = √2 l2 has the least area."""
    a, b = obstacle_ellipse(np.array([[l1, l2, 1.0]]))[0]
    assert ellipse_radius(np.array([l1, l2]), np.array([a, b])) == pytest.approx(1.0)
    for f in (0.75, 0.9, 0.99, 1.01, 1.1, 1.3, 2.0, 5.0):  # A must exceed l1: f > 1/√2
        big_a = f * math.sqrt(2.0) * l1
        big_b = l2 / math.sqrt(1.0 - (l1 / big_a) ** 2)  # so that the corner is on it
        assert big_a * big_b > a * b


@SETTINGS
@given(pab=outside_point())
def test_tangent_points_on_ellipse_and_tangent(pab):
    P, ab = pab
    t_ccw, t_cw = tangent_points(P, ab)
    for T in (t_ccw, t_cw):
        assert (T[0] / ab[0]) ** 2 + (T[1] / ab[1]) ** 2 == pytest.approx(1.0, abs=1e-9)
        normal = np.array([T[0] / ab[0] ** 2, T[1] / ab[1] ** 2])
        chord = T - P
        assert abs(chord @ normal) <= 1e-9 * np.linalg.norm(chord) * np.linalg.norm(normal)
        # the line from P through T does not enter the ellipse
        assert min_scaled_radius_along_ray(P, chord, ab) >= 1.0 - 1e-9
    assert cross(P, t_ccw - P) >= 0.0
    assert cross(P, t_cw - P) <= 0.0
    assert not np.allclose(t_ccw, t_cw)


@pytest.mark.parametrize("scale", [1.0, 0.5, 1e-3])
def test_tangent_points_on_or_inside_is_boundary_point(scale):
    ab = np.array([3.0, 2.0])
    P = scale * np.array([3.0 * math.cos(0.7), 2.0 * math.sin(0.7)])
    t_ccw, t_cw = tangent_points(P, ab)
    expected = np.array([3.0 * math.cos(0.7), 2.0 * math.sin(0.7)])
    np.testing.assert_allclose(t_ccw, expected, atol=1e-12)
    np.testing.assert_allclose(t_cw, expected, atol=1e-12)


def test_tangent_points_circle_closed_form():
    """Unit circle from P = (2, 0): tangent points (1/2, ±√3/2), CCW above."""
    t_ccw, t_cw = tangent_points(np.array([2.0, 0.0]), np.array([1.0, 1.0]))
    np.testing.assert_allclose(t_ccw, [0.5, math.sqrt(3) / 2])
    np.testing.assert_allclose(t_cw, [0.5, -math.sqrt(3) / 2])


@SETTINGS
@given(
    P=hnp.arrays(np.float64, (6, 2), elements=coord()),
    v=hnp.arrays(np.float64, (6, 2), elements=coord(50.0)),
)
def test_turn_direction_convention(P, v):
    turn = turn_direction(P, v)
    assert turn.dtype == np.int8
    for n in range(6):
        assert turn[n] == (1 if P[n, 0] * v[n, 1] - P[n, 1] * v[n, 0] >= 0.0 else -1)


def test_turn_direction_examples():
    # west of the obstacle heading east and a little north passes north: clockwise
    assert turn_direction(np.array([-10.0, 0.0]), np.array([1.0, 0.1])) == -1
    assert turn_direction(np.array([-10.0, 0.0]), np.array([1.0, -0.1])) == 1
    # head-on (zero angular momentum) is counter-clockwise
    assert turn_direction(np.array([-10.0, 0.0]), np.array([1.0, 0.0])) == 1


def ray_march(P: np.ndarray, v: np.ndarray, ab: np.ndarray, t_max: float, n: int = 20001):
    taus = np.linspace(0.0, t_max, n)
    pts = P[None, :] + taus[:, None] * v[None, :]
    return taus, np.hypot(pts[:, 0] / ab[0], pts[:, 1] / ab[1])


@SETTINGS
@given(
    pab=outside_point(1.0 + 1e-6, 20.0),
    aim=st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),
    speed=st.floats(0.1, 50.0),
)
def test_time_to_contact_against_ray_march(pab, aim, speed):
    P, ab = pab
    v = np.array(aim) * ab - P  # towards a point near the ellipse: crossing, grazing or missing
    assume(np.linalg.norm(v) > 1e-9)
    v = speed * v / np.linalg.norm(v)
    tau = float(time_to_contact(P, v, ab))
    t_max = 2.0 * (np.linalg.norm(P) + 2.0 * max(ab)) / speed
    taus, radius = ray_march(P, v, ab, t_max)
    deep = radius < 1.0 - 1e-9
    if np.any(deep):
        assert math.isfinite(tau)
        assert tau <= taus[np.argmax(deep)] + 1e-12
    if math.isfinite(tau):
        assert tau >= 0.0
        assert ellipse_radius(P + tau * v, ab) == pytest.approx(1.0, abs=1e-6)
        before = taus < tau * (1 - 1e-9)
        assert np.all(radius[before] >= 1.0 - 1e-9)
    else:
        assert min_scaled_radius_along_ray(P, v, ab) >= 1.0 - 1e-9


def test_time_to_contact_simple_cases():
    ab = np.array([2.0, 1.0])
    assert time_to_contact(np.array([5.0, 0.0]), np.array([-1.5, 0.0]), ab) == pytest.approx(2.0)
    assert time_to_contact(np.array([5.0, 0.0]), np.array([1.0, 0.0]), ab) == math.inf
    assert time_to_contact(np.array([5.0, 0.0]), np.array([0.0, 0.0]), ab) == math.inf
    assert time_to_contact(np.array([0.5, 0.1]), np.array([1.0, 0.0]), ab) == 0.0
    assert time_to_contact(np.array([2.0, 0.0]), np.array([1.0, 0.0]), ab) == 0.0
    assert time_to_contact(np.array([5.0, 1.5]), np.array([-1.0, 0.0]), ab) == math.inf
    # batched (N, K, 2) against (1, K, 2)
    P = np.array([[[5.0, 0.0], [0.0, 5.0]]])
    v = np.array([[[-1.0, 0.0], [0.0, -2.0]]])
    np.testing.assert_allclose(
        time_to_contact(P, v, np.array([[[2.0, 1.0], [1.0, 1.0]]])), [[3.0, 2.0]]
    )


@SETTINGS
@given(pab=outside_point(), turn=st.sampled_from([-1, 1]))
def test_tangent_direction_points_at_tangent_point(pab, turn):
    P, ab = pab
    chi = tangent_direction(P, ab, np.int8(turn))
    assert np.linalg.norm(chi) == pytest.approx(1.0, abs=1e-12)
    target = tangent_points(P, ab)[0 if turn > 0 else 1]
    np.testing.assert_allclose(chi, (target - P) / np.linalg.norm(target - P), atol=1e-9)
    assert np.sign(cross(P, chi)) == turn


def test_tangent_direction_on_ellipse_follows_ellipse_tangent():
    ab = np.array([3.0, 2.0])
    P = np.array([3.0, 0.0])
    np.testing.assert_allclose(tangent_direction(P, ab, np.int8(1)), [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(tangent_direction(P, ab, np.int8(-1)), [0.0, -1.0], atol=1e-12)


# --------------------------------------------------------------------------- avoidance_velocity


def test_head_on_drone_turns_to_tangent():
    p = CENTRE + np.array([-8.0, 0.3, 0.0])
    v_des = np.array([3.0, 0.0, 0.5])
    v, turn = step(p, v_des, np.zeros(1, dtype=np.int8))
    P = p[:2] - CENTRE[:2]
    assert turn[0] == turn_direction(P, v_des[:2]) == -1
    assert v[2] == v_des[2]
    assert np.linalg.norm(v[:2]) == pytest.approx(3.0, rel=1e-12)
    assert min_scaled_radius_along_ray(P, v[:2], AB) >= 1.0 - 1e-9
    t_cw = tangent_points(P, AB)[1]
    np.testing.assert_allclose(v[:2] / 3.0, (t_cw - P) / np.linalg.norm(t_cw - P), atol=1e-12)
    assert v[1] > 0.0  # clockwise from the west: over the north side


@st.composite
def approaching_drone(draw):
    """A drone in the band outside the ellipse, its desired velocity aimed inside it."""
    theta = draw(angle)
    big_r = draw(st.floats(1.01, 10.0))
    P = AB * big_r * np.array([math.cos(theta), math.sin(theta)])
    t = draw(angle)
    aim = AB * draw(st.floats(0.0, 0.95)) * np.array([math.cos(t), math.sin(t)])
    speed = draw(st.floats(0.1, 50.0))
    d = (aim - P) / np.linalg.norm(aim - P)
    z = CENTRE[2] + draw(st.floats(-3.4, 3.4))
    vz = draw(st.floats(-5.0, 5.0))
    p = np.array([CENTRE[0] + P[0], CENTRE[1] + P[1], z])
    return p, np.array([speed * d[0], speed * d[1], vz])


@SETTINGS
@given(drone=approaching_drone(), turn_prev=st.sampled_from([-1, 0, 1]))
def test_active_drone_flies_tangent_at_desired_speed(drone, turn_prev):
    p, v_des = drone
    params = AvoidanceParams(margin=0.5, lookahead=1e6, escape_speed=1.0)
    v, turn = step(p, v_des, np.array([turn_prev], dtype=np.int8), params)
    P = p[:2] - CENTRE[:2]
    expected_turn = turn_prev if turn_prev != 0 else turn_direction(P, v_des[:2])
    assert turn[0] == expected_turn
    assert v[2] == v_des[2]
    speed = math.hypot(*v_des[:2])
    assert math.hypot(*v[:2]) == pytest.approx(speed, rel=1e-9)
    # the new heading no longer enters the ellipse: contact at most at the tangent point
    assert min_scaled_radius_along_ray(P, v[:2], AB) >= 1.0 - 1e-9
    tau = float(time_to_contact(P, v[:2], AB))
    if math.isfinite(tau):
        target = tangent_points(P, AB)[0 if expected_turn > 0 else 1]
        np.testing.assert_allclose(P + tau * v[:2], target, atol=1e-4 * np.linalg.norm(P))
    assert np.sign(cross(P, v[:2])) == expected_turn


@SETTINGS
@given(
    theta=angle,
    big_r=st.floats(1.01, 10.0),
    heading=angle,
    speed=st.floats(0.1, 50.0),
    dz=st.floats(-3.4, 3.4),
    turn_prev=st.sampled_from([-1, 0, 1]),
)
def test_drone_whose_path_misses_is_untouched(*, theta, big_r, heading, speed, dz, turn_prev):
    P = AB * big_r * np.array([math.cos(theta), math.sin(theta)])
    v_h = speed * np.array([math.cos(heading), math.sin(heading)])
    assume(math.isinf(float(time_to_contact(P, v_h, AB))))
    p = np.array([CENTRE[0] + P[0], CENTRE[1] + P[1], CENTRE[2] + dz])
    v_des = np.array([v_h[0], v_h[1], 1.25])
    v, turn = step(p, v_des, np.array([turn_prev], dtype=np.int8))
    np.testing.assert_array_equal(v, v_des)
    assert turn[0] == 0


@pytest.mark.parametrize("dz", [3.6, -3.6, 50.0])
@pytest.mark.parametrize("turn_prev", [-1, 0, 1])
def test_drone_outside_band_is_untouched(dz, turn_prev):
    p = CENTRE + np.array([-5.0, 0.0, dz])
    v_des = np.array([4.0, 0.0, 0.0])
    v, turn = step(p, v_des, np.array([turn_prev], dtype=np.int8))
    np.testing.assert_array_equal(v, v_des)
    assert turn[0] == 0
    # a drone inside the ellipse's footprint but above the band is not pushed out either
    v, turn = step(CENTRE + np.array([0.0, 0.0, dz]), v_des, np.array([turn_prev], dtype=np.int8))
    np.testing.assert_array_equal(v, v_des)


def test_far_drone_beyond_lookahead_is_untouched_but_hysteresis_keeps_turn():
    """Beyond lookahead a fresh drone flies on; one already turning keeps its sense."""
    p = CENTRE + np.array([-50.0, 0.5, 0.0])
    v_des = np.array([2.0, 0.0, 0.0])  # contact in ~23 s > lookahead 4 s
    P = p[:2] - CENTRE[:2]
    assert turn_direction(P, v_des[:2]) == -1
    v, turn = step(p, v_des, np.zeros(1, dtype=np.int8))
    np.testing.assert_array_equal(v, v_des)
    assert turn[0] == 0
    v, turn = step(p, v_des, np.array([1], dtype=np.int8))  # opposite to the fresh choice
    assert turn[0] == 1
    t_ccw = tangent_points(P, AB)[0]
    np.testing.assert_allclose(v[:2], 2.0 * (t_ccw - P) / np.linalg.norm(t_ccw - P), atol=1e-12)


def test_turn_state_persists_while_desired_path_crosses():
    """Feeding the turn back in, the sense is kept until the desired path stops crossing."""
    p = CENTRE + np.array([-6.0, -0.2, 0.0])
    v_des = np.array([2.0, 0.0, 0.0])
    _, turn = step(p, v_des, np.zeros(1, dtype=np.int8))
    first = int(turn[0])
    assert first == 1
    # the drone has moved sideways; its desired velocity still crosses but now has the
    # opposite angular momentum: the sense must not flip
    p2 = CENTRE + np.array([-4.0, 0.3, 0.0])
    assert turn_direction(p2[:2] - CENTRE[:2], v_des[:2]) == -1
    v2, turn2 = step(p2, v_des, turn)
    assert turn2[0] == first
    t_ccw = tangent_points(p2[:2] - CENTRE[:2], AB)[0]
    d = t_ccw - (p2[:2] - CENTRE[:2])
    np.testing.assert_allclose(v2[:2], 2.0 * d / np.linalg.norm(d), atol=1e-12)
    # once the desired path misses, the state is released and v_des is flown as is
    v3, turn3 = step(CENTRE + np.array([-4.0, 6.0, 0.0]), v_des, turn2)
    assert turn3[0] == 0
    np.testing.assert_array_equal(v3, v_des)


@SETTINGS
@given(
    theta=angle,
    depth=st.one_of(st.just(0.0), st.floats(1e-6, 1.0)),
    v_des=hnp.arrays(np.float64, 3, elements=coord(50.0)),
    dz=st.floats(-3.4, 3.4),
    turn_prev=st.sampled_from([-1, 0, 1]),
)
def test_drone_inside_ellipse_leaves_outward(theta, depth, v_des, dz, turn_prev):
    P = AB * depth * np.array([math.cos(theta), math.sin(theta)])
    p = np.array([CENTRE[0] + P[0], CENTRE[1] + P[1], CENTRE[2] + dz])
    P = p[:2] - CENTRE[:2]
    assume(ellipse_radius(P, AB) <= 1.0)
    v, turn = step(p, v_des, np.array([turn_prev], dtype=np.int8))
    assert np.all(np.isfinite(v))
    assert v[2] == v_des[2]
    speed = max(math.hypot(*v_des[:2]), PARAMS.escape_speed)
    assert math.hypot(*v[:2]) == pytest.approx(speed, rel=1e-9)
    if np.any(P != 0.0):
        normal = P / AB**2
        np.testing.assert_allclose(
            v[:2], speed * normal / np.linalg.norm(normal), rtol=1e-9, atol=1e-12 * speed
        )
        assert v[:2] @ P > 0.0
    else:
        np.testing.assert_allclose(v[:2], [speed, 0.0])
    assert turn[0] == turn_prev


@pytest.mark.parametrize("offset", [3e-12, 1e-13])
def test_escape_speed_holds_very_near_the_centre(offset):
    v, _ = step(CENTRE + np.array([offset, 0.0, 0.0]), np.zeros(3), np.zeros(1, dtype=np.int8))
    np.testing.assert_allclose(v[:2], [PARAMS.escape_speed, 0.0], rtol=1e-9)


def test_earliest_contact_obstacle_is_avoided():
    obstacles = Obstacles(
        np.array([[30.0, 0.0, 0.0], [10.0, 0.0, 0.0]]), np.array([[1.0, 1.0, 5.0], [1.0, 1.0, 5.0]])
    )
    params = AvoidanceParams(margin=0.0, lookahead=100.0)
    p = np.array([[0.0, 0.1, 0.0]])
    v_des = np.array([[1.0, 0.0, 0.0]])
    v, turn = avoidance_velocity(p, v_des, obstacles, params, np.zeros((1, 2), dtype=np.int8))
    assert turn.shape == (1, 2)
    np.testing.assert_array_equal(turn[0], [-1, -1])
    ab = np.array([math.sqrt(2.0), math.sqrt(2.0)])
    expected = tangent_direction(p[0, :2] - [10.0, 0.0], ab, np.int8(-1))
    np.testing.assert_allclose(v[0, :2], expected, atol=1e-12)


def test_no_obstacles_is_identity():
    p = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    v_des = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 1.0]])
    v, turn = avoidance_velocity(p, v_des, Obstacles.none(), PARAMS, np.zeros((2, 0), np.int8))
    np.testing.assert_array_equal(v, v_des)
    assert turn.shape == (2, 0)
    assert v is not v_des


@settings(max_examples=25, deadline=None)
@given(
    offsets=st.lists(st.floats(-12.0, 12.0), min_size=1, max_size=12),
    goal_y=st.floats(-4.0, 4.0),
    speed=st.floats(1.0, 5.0),
)
@example(offsets=[0.0, 1e-9, -1e-9], goal_y=0.0, speed=2.0)  # dead centre: zero momentum
@example(offsets=[0.2, -0.2, 4.0, -4.0], goal_y=-0.2, speed=2.0)
def test_closed_loop_reaches_goal_without_entering(offsets, goal_y, speed):
    """Euler-integrated avoidance reaches a goal behind the obstacle from any lateral offset
    (no local minima) and never enters the margin ellipse. The drones are independent (one
    obstacle, no formation law), so each example integrates a batch of start offsets."""
    n = len(offsets)
    p = CENTRE + np.column_stack([np.full(n, -25.0), offsets, np.zeros(n)])
    goal = CENTRE + np.array([25.0, goal_y, 0.0])
    dt = 0.05
    turn = np.zeros((n, 1), dtype=np.int8)
    min_r = np.full(n, math.inf)
    box_ab = obstacle_ellipse(HALF[None, :])[0]
    for _ in range(2000):
        to_goal = goal - p
        dist = np.linalg.norm(to_goal, axis=1)
        if np.all(dist < 1e-3):
            break
        v_des = to_goal / np.maximum(dist, 1e-12)[:, None] * np.minimum(speed, dist / dt)[:, None]
        v, turn = avoidance_velocity(p, v_des, OBSTACLE, PARAMS, turn)
        assert np.all(np.isfinite(v))
        p = p + dt * v
        min_r = np.minimum(min_r, ellipse_radius(p[:, :2] - CENTRE[:2], AB))
        assert np.all(ellipse_radius(p[:, :2] - CENTRE[:2], box_ab) > 1.0)
    assert np.all(np.linalg.norm(goal - p, axis=1) < 1e-3)
    assert np.all(min_r >= 1.0 - 1e-9)
    assert np.all(box_signed_distance(p, OBSTACLE) > 0.0)


# --------------------------------------------------------------------------- box distance


@SETTINGS
@given(p=hnp.arrays(np.float64, (5, 3), elements=coord(50.0)))
def test_box_signed_distance_against_reference(p):
    obstacles = Obstacles(
        np.array([[1.0, 2.0, 3.0], [-10.0, 0.0, 5.0]]), np.array([[2.0, 3.0, 4.0], [1.0, 1.0, 1.0]])
    )
    out = box_signed_distance(p, obstacles)
    assert out.shape == (5, 2)
    for n in range(5):
        for k in range(2):
            lo = obstacles.centres[k] - obstacles.half_extents[k]
            hi = obstacles.centres[k] + obstacles.half_extents[k]
            nearest = np.clip(p[n], lo, hi)
            outside = float(np.linalg.norm(p[n] - nearest))
            if outside > 0.0:
                assert out[n, k] == pytest.approx(outside, rel=1e-9, abs=1e-12)
            else:
                depth = min(float(np.min(p[n] - lo)), float(np.min(hi - p[n])))
                assert out[n, k] == pytest.approx(-depth, rel=1e-9, abs=1e-12)
    assert box_signed_distance(p, Obstacles.none()).shape == (5, 0)


# --------------------------------------------------------------------------- parameters


@pytest.mark.parametrize(
    "centres, half",
    [
        (np.zeros((2, 3)), np.ones((1, 3))),
        (np.array([[0.0, math.nan, 0.0]]), np.ones((1, 3))),
        (np.zeros((1, 3)), np.array([[1.0, 0.0, 1.0]])),
        (np.zeros((1, 3)), np.array([[1.0, -1.0, 1.0]])),
        (np.zeros((1, 3)), np.array([[1.0, math.inf, 1.0]])),
    ],
)
def test_obstacles_reject_bad_boxes(centres, half):
    with pytest.raises(ValueError):
        Obstacles(centres, half)


def test_obstacles_reshape_and_len():
    obstacles = Obstacles(np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.0, 1.0]))
    assert len(obstacles) == 1
    assert obstacles.centres.shape == (1, 3)
    assert len(Obstacles.none()) == 0


@pytest.mark.parametrize(
    "kwargs",
    [{"margin": -0.1}, {"lookahead": 0.0}, {"escape_speed": -1.0}, {"lookahead": math.nan}],
)
def test_avoidance_params_reject_bad_values(kwargs):
    with pytest.raises(ValueError):
        AvoidanceParams(**kwargs)
