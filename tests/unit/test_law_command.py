"""Unit and property tests of the per-drone command law: formation, avoidance, envelope."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tests.strategies import SETTINGS, coord, vec
from vehicle_link.laws.avoidance import (
    AvoidanceParams,
    Obstacles,
    avoidance_velocity,
    obstacle_ellipse,
)
from vehicle_link.laws.command_law import LawSet, formation_velocity, velocity_command
from vehicle_link.laws.envelope import Envelope, apply_envelope
from vehicle_link.laws.formation import (
    FormationGains,
    coulomb_repulsion_cutoff,
    sphere_attraction,
)
from vehicle_link.laws.guidance import GuidanceGains, centre_velocity


def reference_velocity(p, p_c, v_c, sphere, *, r_a, k_s, k_r, limit):
    """v_c + sat(F_s + F_r) for members, v_c otherwise, in plain Python (SPEC §3)."""
    out = []
    for n in range(len(p)):
        d = [p[n][c] - p_c[c] for c in range(3)]
        r2 = sum(x * x for x in d)
        f = [-k_s * d[c] * (r2 - r_a**2) for c in range(3)]
        for m in range(len(p)):
            if m != n:
                e = [p[n][c] - p[m][c] for c in range(3)]
                r = math.sqrt(sum(x * x for x in e))
                f = [f[c] + k_r * e[c] / r**3 for c in range(3)]
        norm = math.sqrt(sum(x * x for x in f))
        s = min(1.0, limit / norm) if norm > 0 else 1.0
        out.append([v_c[c] + (s * f[c] if sphere[n] else 0.0) for c in range(3)])
    return np.array(out)


@SETTINGS
@given(
    n=st.integers(1, 6),
    data=st.data(),
    r_a=st.floats(0.5, 10.0),
    k_s=st.floats(0.01, 5.0),
    k_r=st.floats(0.0, 5.0),
    limit=st.floats(0.1, 20.0),
)
def test_formation_velocity_matches_reference(*, n, data, r_a, k_s, k_r, limit):
    p = data.draw(vec((n, 3), 20.0))
    p_c = data.draw(vec(3, 20.0))
    v_c = data.draw(vec(3, 50.0))
    sphere = data.draw(hnp.arrays(np.bool_, n))
    dist = [math.dist(p[i], p[j]) for i in range(n) for j in range(i + 1, n)]
    assume(min(dist, default=1.0) > 1e-2)
    assume(np.all(np.linalg.norm(p - p_c, axis=1) > 0))
    gains = FormationGains(r_a=r_a, k_s=k_s, k_r=k_r, saturation=limit)
    out = formation_velocity(p, p_c, v_c, sphere, gains)
    ref = reference_velocity(p, p_c, v_c, sphere, r_a=r_a, k_s=k_s, k_r=k_r, limit=limit)
    np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-9 * (limit + np.abs(v_c).max()))
    np.testing.assert_array_equal(out[~sphere], np.broadcast_to(v_c, (n, 3))[~sphere])
    assert np.all(np.linalg.norm(out - v_c, axis=1) <= limit * (1 + 1e-12))


def test_formation_velocity_uses_cutoff_when_configured():
    p = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 1.0]])
    p_c, v_c = np.zeros(3), np.array([1.0, 2.0, 0.0])
    sphere = np.ones(4, dtype=bool)
    exact = formation_velocity(p, p_c, v_c, sphere, FormationGains(1.0, 1.0, 5.0, 1e6))
    cut = formation_velocity(p, p_c, v_c, sphere, FormationGains(1.0, 1.0, 5.0, 1e6, r_cut=10.0))
    assert not np.allclose(exact, cut)
    expected = v_c + sphere_attraction(p, p_c, 1.0, 1.0) + coulomb_repulsion_cutoff(p, 5.0, 10.0)
    np.testing.assert_allclose(cut, expected, rtol=1e-12)


def test_leader_repels_members_but_flies_the_centre_command():
    """A leader outside the sphere mask flies v_c and still pushes a member away."""
    p_c = np.zeros(3)
    v_c = np.array([0.5, 0.0, 0.0])
    p = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])  # leader at the centre, member on sphere
    gains = FormationGains(r_a=2.0, k_s=5.0, k_r=1.0, saturation=10.0)
    v = formation_velocity(p, p_c, v_c, np.array([False, True]), gains)
    np.testing.assert_array_equal(v[0], v_c)
    np.testing.assert_allclose(v[1], v_c + np.array([0.25, 0.0, 0.0]), rtol=1e-12)


def test_velocity_command_composes_the_stages():
    """velocity_command = envelope(avoidance(formation)) with the turn state threaded."""
    obstacles = Obstacles(np.array([[10.0, 0.0, 5.0]]), np.array([[2.0, 2.0, 5.0]]))
    laws = LawSet(
        gains=FormationGains(r_a=2.0, k_s=1.0, k_r=1.0, saturation=3.0),
        avoidance=AvoidanceParams(),
        obstacles=obstacles,
        envelope=Envelope(
            max_speed_h=4.0,
            max_speed_v=2.0,
            altitude_floor=1.0,
            altitude_ceiling=50.0,
            min_separation=1.0,
        ),
    )
    p = np.array([[4.0, 0.5, 5.0], [0.0, 2.0, 5.0], [0.0, 0.0, 0.5], [0.0, 0.3, 0.5]])
    p_c = np.array([1.0, 0.0, 5.0])
    v_c = np.array([3.0, 0.0, 0.0])
    sphere = np.array([True, True, True, False])
    turn_prev = np.zeros((4, 1), dtype=np.int8)
    cmd = velocity_command(p, p_c, v_c, sphere, laws, turn_prev)
    v_form = formation_velocity(p, p_c, v_c, sphere, laws.gains)
    v_avoid, turn = avoidance_velocity(p, v_form, obstacles, laws.avoidance, turn_prev)
    safe = apply_envelope(p, v_avoid, laws.envelope)
    np.testing.assert_array_equal(cmd.v_formation, v_form)
    np.testing.assert_array_equal(cmd.turn, turn)
    np.testing.assert_array_equal(cmd.v, safe.v)
    np.testing.assert_array_equal(cmd.clipped, safe.clipped)
    assert np.any(turn != 0)  # the first drone is avoiding
    assert np.any(cmd.clipped)  # and something was clipped


# --------------------------------------------------------------------------- no NaN ever


ENVELOPES = [
    Envelope(max_speed_h=8.0, max_speed_v=3.0, altitude_floor=1.0, altitude_ceiling=120.0),
    Envelope(
        max_speed_h=5.0,
        max_speed_v=2.0,
        altitude_floor=-10.0,
        altitude_ceiling=60.0,
        min_separation=2.0,
        horizon=0.5,
        fence_radius=300.0,
        fence_centre=(10.0, -5.0),
    ),
    Envelope(
        max_speed_h=12.0,
        max_speed_v=4.0,
        altitude_floor=0.0,
        altitude_ceiling=400.0,
        min_separation=5.0,
        horizon=2.0,
        fence_polygon=np.array([[-500.0, -500.0], [500.0, -500.0], [0.0, 600.0]]),
    ),
]


@st.composite
def scenes(draw):
    """Random finite states with the degenerate cases planted: coincident drones, drones at
    the centre, the centre on the target, drones on, inside and at the centre of ellipses."""
    n = draw(st.integers(1, 6))
    p = draw(vec((n, 3)))
    p_c = draw(vec(3))
    k = draw(st.integers(0, 2))
    centres = draw(vec((k, 3), 200.0))
    half = draw(hnp.arrays(np.float64, (k, 3), elements=st.floats(0.1, 20.0)))
    obstacles = Obstacles(centres, half) if k else Obstacles.none()
    margin = draw(st.floats(0.0, 2.0))
    ab = obstacle_ellipse(obstacles.half_extents, margin)
    for i in range(n):
        kind = draw(st.sampled_from(["free", "copy", "centre", "on", "inside", "core"]))
        if kind == "copy":
            p[i] = p[draw(st.integers(0, n - 1))]
        elif kind == "centre":
            p[i] = p_c
        elif kind in ("on", "inside", "core") and k:
            j = draw(st.integers(0, k - 1))
            t = draw(st.floats(-math.pi, math.pi))
            scale = {"on": 1.0, "inside": draw(st.floats(0.0, 1.0)), "core": 0.0}[kind]
            p[i, :2] = obstacles.centres[j, :2] + scale * ab[j] * [math.cos(t), math.sin(t)]
            p[i, 2] = obstacles.centres[j, 2] + draw(st.floats(-1.0, 1.0)) * half[j, 2]
    p_t = p_c[:2].copy() if draw(st.booleans()) else draw(vec(2))
    v_t = draw(vec(2, 50.0))
    guidance = GuidanceGains(
        r_d=draw(st.floats(0.5, 50.0)),
        v0=draw(st.floats(0.1, 20.0)),
        k_a=draw(st.floats(0.1, 3.0)),
        max_speed=draw(st.floats(0.5, 50.0)),
        altitude=draw(coord(200.0)),
    )
    gains = FormationGains(
        r_a=draw(st.floats(0.5, 10.0)),
        k_s=draw(st.floats(0.01, 5.0)),
        k_r=draw(st.floats(0.0, 5.0)),
        saturation=draw(st.floats(0.1, 20.0)),
        r_cut=draw(st.one_of(st.none(), st.floats(0.5, 100.0))),
    )
    laws = LawSet(
        gains=gains,
        avoidance=AvoidanceParams(
            margin=margin,
            lookahead=draw(st.floats(0.1, 20.0)),
            escape_speed=draw(st.floats(0.1, 5.0)),
        ),
        obstacles=obstacles,
        envelope=draw(st.sampled_from(ENVELOPES)),
    )
    sphere = draw(hnp.arrays(np.bool_, n))
    turn_prev = draw(hnp.arrays(np.int8, (n, k), elements=st.sampled_from([-1, 0, 1])))
    return p, p_c, p_t, v_t, guidance, sphere, laws, turn_prev


@SETTINGS
@given(scene=scenes())
def test_no_nan_or_inf_leaves_the_laws(scene):
    p, p_c, p_t, v_t, guidance, sphere, laws, turn_prev = scene
    v_c = centre_velocity(p_c, p_t, v_t, guidance)
    assert np.all(np.isfinite(v_c))
    v_form = formation_velocity(p, p_c, v_c, sphere, laws.gains)
    assert np.all(np.isfinite(v_form))
    a_c = np.array([1.0, -2.0, 0.5])
    cmd = velocity_command(p, p_c, v_c, sphere, laws, turn_prev, a_c=a_c)
    for field in (cmd.v, cmd.v_formation, cmd.a):
        assert field.shape == p.shape
        assert np.all(np.isfinite(field))
    assert cmd.turn.shape == turn_prev.shape
    assert set(np.unique(cmd.turn)) <= {-1, 0, 1}
    env = laws.envelope
    assert np.all(np.hypot(cmd.v[:, 0], cmd.v[:, 1]) <= env.max_speed_h + 1e-9)
    assert np.all(np.abs(cmd.v[:, 2]) <= env.max_speed_v + 1e-9)
    # the command is bounded by the laws' own limits before the envelope, too
    assert np.all(np.linalg.norm(v_form - v_c, axis=1) <= laws.gains.saturation * (1 + 1e-12))


def test_acceleration_feed_forward_only_for_unmodified_setpoints():
    """a_c is passed on saturated at max_accel, and zeroed where avoidance or the envelope
    changed the setpoint; without a_c it is zero."""
    laws = LawSet(
        gains=FormationGains(r_a=2.0, k_s=1.0, k_r=0.1, saturation=3.0),
        avoidance=AvoidanceParams(),
        obstacles=Obstacles(np.array([[10.0, 0.0, 5.0]]), np.array([[2.0, 2.0, 5.0]])),
        envelope=Envelope(
            max_speed_h=10.0,
            max_speed_v=3.0,
            altitude_floor=1.0,
            altitude_ceiling=50.0,
            max_accel=2.0,
        ),
    )
    p = np.array([[-20.0, 0.0, 20.0], [4.0, 0.2, 5.0], [-20.0, 5.0, 0.5]])  # free, avoiding, low
    p_c, v_c = np.array([-20.0, 2.0, 20.0]), np.array([3.0, 0.0, 0.0])
    sphere = np.array([True, False, False])
    turn = np.zeros((3, 1), dtype=np.int8)
    cmd = velocity_command(p, p_c, v_c, sphere, laws, turn)
    np.testing.assert_array_equal(cmd.a, 0.0)
    cmd = velocity_command(p, p_c, v_c, sphere, laws, turn, a_c=np.array([3.0, 4.0, 0.0]))
    assert cmd.turn[1, 0] != 0
    assert cmd.clipped[2].any()
    assert not cmd.clipped[0].any()
    np.testing.assert_allclose(cmd.a[0], [1.2, 1.6, 0.0])
    np.testing.assert_array_equal(cmd.a[1:], 0.0)
