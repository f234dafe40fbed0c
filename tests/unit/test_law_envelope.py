"""Unit and property tests of the safety envelope (SPEC §3, always applied last)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sim_vehicle.dynamics import step as vehicle_step
from tests.strategies import SETTINGS, coord
from vehicle_link.laws.envelope import Clip, Envelope, _project_halfspaces, apply_envelope
from vehicle_link.mission.schema import VehicleModel

TRIANGLE = np.array([[0.0, 0.0], [40.0, 0.0], [0.0, 30.0]])
HEXAGON = np.array(
    [[10.0, -20.0], [30.0, -5.0], [30.0, 15.0], [5.0, 25.0], [-20.0, 10.0], [-15.0, -15.0]]
)
SQUARE = np.array([[0.0, -50.0], [50.0, 0.0], [0.0, 50.0], [-50.0, 0.0]])
POLYGONS = [TRIANGLE, HEXAGON, SQUARE, TRIANGLE[::-1], HEXAGON[::-1], SQUARE[::-1]]


def maybe_bad(bound: float) -> st.SearchStrategy[float]:
    return st.one_of(coord(bound), st.sampled_from([math.nan, math.inf, -math.inf]))


def rows(n: int, bound: float, bad: bool = False) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, (n, 3), elements=maybe_bad(bound) if bad else coord(bound))


def edges(polygon: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals and offsets of a convex polygon (independent of the law)."""
    centroid = polygon.mean(axis=0)
    normals, offsets = [], []
    for i in range(len(polygon)):
        a, b = polygon[i], polygon[(i + 1) % len(polygon)]
        n = np.array([b[1] - a[1], a[0] - b[0]])
        n /= np.linalg.norm(n)
        if n @ (centroid - a) > 0:
            n = -n
        normals.append(n)
        offsets.append(n @ a)
    return np.array(normals), np.array(offsets)


@st.composite
def envelopes(draw, fence: str | None = None, min_sep: bool = True):
    floor = draw(st.floats(-50.0, 100.0))
    kind = fence if fence is not None else draw(st.sampled_from(["none", "cylinder", "polygon"]))
    kwargs = {}
    if kind == "cylinder":
        kwargs["fence_radius"] = draw(st.floats(1.0, 500.0))
        kwargs["fence_centre"] = (draw(coord(100.0)), draw(coord(100.0)))
    elif kind == "polygon":
        kwargs["fence_polygon"] = draw(st.sampled_from(POLYGONS))
    return Envelope(
        max_speed_h=draw(st.floats(0.5, 30.0)),
        max_speed_v=draw(st.floats(0.2, 10.0)),
        altitude_floor=floor,
        altitude_ceiling=floor + draw(st.floats(1.0, 200.0)),
        min_separation=draw(st.one_of(st.just(0.0), st.floats(0.5, 10.0))) if min_sep else 0.0,
        horizon=draw(st.floats(0.1, 5.0)),
        **kwargs,
    )


def wide(**kwargs) -> Envelope:
    """An envelope whose limits are far away unless overridden."""
    base = {"max_speed_h": 1e6, "max_speed_v": 1e6, "altitude_floor": -1e6, "altitude_ceiling": 1e6}
    base.update(kwargs)
    return Envelope(**base)


# --------------------------------------------------------------------------- always bounded


@SETTINGS
@given(n=st.integers(1, 6), data=st.data(), env=envelopes())
def test_output_finite_and_speed_bounded(n, data, env):
    p = data.draw(rows(n, 1e3, bad=True))
    v = data.draw(rows(n, 50.0, bad=True))
    out = apply_envelope(p, v, env)
    assert out.v.shape == (n, 3)
    assert out.clipped.shape == (n, len(Clip))
    assert out.clipped.dtype == np.bool_
    assert np.all(np.isfinite(out.v))
    assert np.all(np.hypot(out.v[:, 0], out.v[:, 1]) <= env.max_speed_h + 1e-9)
    assert np.all(np.abs(out.v[:, 2]) <= env.max_speed_v + 1e-9)
    bad = ~np.all(np.isfinite(p), axis=1) | ~np.all(np.isfinite(v), axis=1)
    np.testing.assert_array_equal(out.clipped[:, Clip.NONFINITE], bad)


# --------------------------------------------------------------------------- altitude band


@SETTINGS
@given(data=st.data(), env=envelopes(min_sep=False), frac=st.floats(0.0, 1.0))
def test_inside_band_predicted_altitude_stays_inside(data, env, frac):
    z = env.altitude_floor + frac * (env.altitude_ceiling - env.altitude_floor)
    z = min(max(z, env.altitude_floor), env.altitude_ceiling)
    p = np.array([[data.draw(coord(100.0)), data.draw(coord(100.0)), z]])
    v = data.draw(rows(1, 50.0))
    out = apply_envelope(p, v, env).v
    z_pred = z + out[0, 2] * env.horizon
    tol = 1e-9 * (abs(env.altitude_floor) + abs(env.altitude_ceiling) + 1.0)
    assert env.altitude_floor - tol <= z_pred <= env.altitude_ceiling + tol


@SETTINGS
@given(
    data=st.data(), env=envelopes(min_sep=False), gap=st.floats(1e-6, 500.0), above=st.booleans()
)
def test_outside_band_vertical_speed_points_back(data, env, gap, above):
    z = env.altitude_ceiling + gap if above else env.altitude_floor - gap
    p = np.array([[data.draw(coord(100.0)), data.draw(coord(100.0)), z]])
    v = data.draw(rows(1, 50.0))
    out = apply_envelope(p, v, env)
    vz = out.v[0, 2]
    if above:
        assert vz < 0.0
    else:
        assert vz > 0.0
    # at least as fast as needed to be back within the horizon, as far as max_speed_v allows
    gap = z - env.altitude_ceiling if above else env.altitude_floor - z
    assert abs(vz) >= min(env.max_speed_v, gap / env.horizon) * (1 - 1e-9)
    assert out.clipped[0, Clip.ALTITUDE] or out.clipped[0, Clip.SPEED_V] or vz == v[0, 2]


def test_altitude_flags():
    env = wide(altitude_floor=0.0, altitude_ceiling=100.0, max_speed_v=3.0, horizon=2.0)
    p = np.array([[0.0, 0.0, 99.0], [0.0, 0.0, -10.0], [0.0, 0.0, 50.0], [0.0, 0.0, 50.0]])
    v = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, -2.0], [0.0, 0.0, 5.0]])
    out = apply_envelope(p, v, env)
    np.testing.assert_allclose(out.v[:, 2], [0.5, 3.0, -2.0, 3.0])
    np.testing.assert_array_equal(out.clipped[:, Clip.ALTITUDE], [True, True, False, False])
    np.testing.assert_array_equal(out.clipped[:, Clip.SPEED_V], [False, True, False, True])


# --------------------------------------------------------------------------- cylinder fence


@st.composite
def inside_cylinder(draw, env: Envelope):
    r = draw(st.floats(0.0, 1.0)) * env.fence_radius
    t = draw(st.floats(-math.pi, math.pi))
    cx, cy = env.fence_centre
    return np.array([cx + r * math.cos(t), cy + r * math.sin(t), draw(coord(100.0))])


@SETTINGS
@given(data=st.data(), env=envelopes(fence="cylinder", min_sep=False))
def test_cylinder_inside_predicted_radial_position_capped(data, env):
    """What the law does enforce: the radial component of the predicted offset stays <= R."""
    p = data.draw(inside_cylinder(env))
    v = data.draw(rows(1, 50.0))
    out = apply_envelope(p[None, :], v, env).v[0]
    rel = p[:2] - np.array(env.fence_centre)
    r = np.linalg.norm(rel)
    assume(r > 1e-9)
    e = rel / r
    assert (rel + out[:2] * env.horizon) @ e <= env.fence_radius * (1 + 1e-9)


@SETTINGS
@given(data=st.data(), env=envelopes(fence="cylinder", min_sep=False))
@example(data=None, env=None)
def test_cylinder_inside_predicted_position_stays_inside(data, env):
    if env is None:  # the explicit counter-example
        env = Envelope(30.0, 3.0, -100.0, 100.0, fence_radius=10.0, horizon=1.0)
        p, v = np.array([9.9, 0.0, 0.0]), np.array([[0.0, 5.0, 0.0]])
    else:
        p, v = data.draw(inside_cylinder(env)), data.draw(rows(1, 50.0))
    out = apply_envelope(p[None, :], v, env).v[0]
    predicted = p[:2] + out[:2] * env.horizon - np.array(env.fence_centre)
    assert np.linalg.norm(predicted) <= env.fence_radius * (1 + 1e-9)


@SETTINGS
@given(
    data=st.data(),
    env=envelopes(fence="cylinder", min_sep=False),
    excess=st.floats(1e-3, 500.0),
    t=st.floats(-math.pi, math.pi),
)
def test_cylinder_outside_radial_velocity_inward(data, env, excess, t):
    r = env.fence_radius + excess
    cx, cy = env.fence_centre
    p = np.array([[cx + r * math.cos(t), cy + r * math.sin(t), data.draw(coord(100.0))]])
    v = data.draw(rows(1, 50.0))
    out = apply_envelope(p, v, env)
    e = np.array([math.cos(t), math.sin(t)])
    assert out.v[0, :2] @ e < 0.0
    assert not env.inside_fence(p[:, :2])[0]


# --------------------------------------------------------------------------- polygon fence


@st.composite
def inside_polygon(draw, polygon: np.ndarray):
    w = np.array([draw(st.floats(0.0, 1.0)) for _ in polygon])
    assume(w.sum() > 1e-6)
    xy = (w / w.sum()) @ polygon
    return np.array([xy[0], xy[1], draw(coord(100.0))])


@SETTINGS
@given(data=st.data(), env=envelopes(fence="polygon", min_sep=False))
def test_polygon_inside_predicted_position_stays_inside(data, env):
    p = data.draw(inside_polygon(env.fence_polygon))
    v = data.draw(rows(1, 50.0))
    out = apply_envelope(p[None, :], v, env).v[0]
    normals, offsets = edges(env.fence_polygon)
    predicted = p[:2] + out[:2] * env.horizon
    assert np.all(normals @ predicted <= offsets + 1e-9 * (np.abs(offsets) + 1.0))


@SETTINGS
@given(
    data=st.data(),
    env=envelopes(fence="polygon", min_sep=False),
    t=st.floats(-math.pi, math.pi),
    dist=st.floats(0.01, 1e3),
)
def test_polygon_outside_velocity_reduces_every_violation(data, env, t, dist):
    normals, offsets = edges(env.fence_polygon)
    # a point outside: push a boundary point outwards along the edge normal, then jitter
    k = data.draw(st.integers(0, len(normals) - 1))
    a, b = env.fence_polygon[k], env.fence_polygon[(k + 1) % len(env.fence_polygon)]
    s = data.draw(st.floats(0.0, 1.0))
    xy = a + s * (b - a) + normals[k] * dist + 0.5 * dist * np.array([math.cos(t), math.sin(t)])
    violated = normals @ xy > offsets
    assume(np.any(violated))
    p = np.array([[xy[0], xy[1], data.draw(coord(100.0))]])
    v = data.draw(rows(1, 50.0))
    out = apply_envelope(p, v, env)
    assert np.all(normals[violated] @ out.v[0, :2] < 0.0)
    assert out.clipped[0].any() or np.allclose(out.v[0, :2], v[0, :2])


@pytest.mark.parametrize(
    "polygon",
    [
        np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [5.0, 3.0], [0.0, 10.0]]),  # dart
        np.array([[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]]),  # bow tie
        np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [0.0, 10.0]]),  # collinear
        np.array([[0.0, 0.0], [0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]),  # repeated
        np.array([[0.0, 0.0], [10.0, 0.0]]),  # too few
        np.array([[0.0, 0.0], [10.0, math.nan], [0.0, 10.0]]),  # not finite
        np.array([0.0, 0.0, 10.0, 0.0, 0.0, 10.0]),  # wrong shape
    ],
)
def test_bad_polygon_rejected(polygon):
    with pytest.raises(ValueError, match="fence_polygon"):
        Envelope(5.0, 2.0, 0.0, 100.0, fence_polygon=polygon)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_speed_h": 0.0},
        {"max_speed_v": -1.0},
        {"horizon": 0.0},
        {"min_separation": -1.0},
        {"altitude_floor": 10.0, "altitude_ceiling": 10.0},
        {"altitude_floor": math.nan},
        {"fence_radius": 0.0},
    ],
)
def test_bad_envelope_rejected(kwargs):
    with pytest.raises(ValueError):
        wide(**kwargs)


@pytest.mark.parametrize("polygon", POLYGONS)
def test_inside_fence_matches_reference(polygon):
    env = wide(fence_polygon=polygon)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-60.0, 60.0, (500, 2))
    normals, offsets = edges(polygon)
    expected = np.all(xy @ normals.T <= offsets, axis=1)
    np.testing.assert_array_equal(env.inside_fence(xy), expected)


# --------------------------------------------------------------------------- flags


def test_in_bounds_setpoint_untouched_and_unflagged():
    env = Envelope(
        10.0,
        3.0,
        0.0,
        100.0,
        min_separation=2.0,
        horizon=1.0,
        fence_radius=200.0,
        fence_polygon=SQUARE,
    )
    p = np.array([[0.0, 0.0, 50.0], [10.0, 0.0, 50.0], [0.0, 10.0, 20.0]])
    v = np.array([[1.0, 2.0, 0.5], [-3.0, 4.0, -2.9], [0.0, 0.0, 0.0]])
    out = apply_envelope(p, v, env)
    np.testing.assert_array_equal(out.v, v)
    assert not np.any(out.clipped)


@SETTINGS
@given(n=st.integers(1, 5), data=st.data(), env=envelopes())
def test_flags_set_exactly_when_a_stage_changes_the_setpoint(n, data, env):
    p = data.draw(rows(n, 200.0))
    v = data.draw(rows(n, 50.0))
    out = apply_envelope(p, v, env)
    changed = np.max(np.abs(out.v - v), axis=1)
    flagged = np.any(out.clipped, axis=1)
    assert np.all(changed[~flagged] <= 1e-11)
    # (a flagged setpoint may come out unchanged: e.g. the altitude stage raises vz to get
    # back into the band and the speed stage clips it back to the input value)
    assert not np.any(out.clipped[:, Clip.NONFINITE])


@SETTINGS
@given(n=st.integers(1, 5), data=st.data(), max_h=st.floats(0.5, 30.0), max_v=st.floats(0.2, 10.0))
def test_speed_flags_match_input_speeds(n, data, max_h, max_v):
    """Without fences, separation or an active altitude band only the speed stages act."""
    env = wide(max_speed_h=max_h, max_speed_v=max_v)
    p = data.draw(rows(n, 1e3))
    v = data.draw(rows(n, 50.0))
    out = apply_envelope(p, v, env)
    speed = np.hypot(v[:, 0], v[:, 1])
    np.testing.assert_array_equal(out.clipped[:, Clip.SPEED_H], speed > max_h)
    np.testing.assert_array_equal(out.clipped[:, Clip.SPEED_V], np.abs(v[:, 2]) > max_v)
    for column in (Clip.NONFINITE, Clip.SEPARATION, Clip.GEOFENCE, Clip.ALTITUDE):
        assert not np.any(out.clipped[:, column])
    over = speed > max_h
    np.testing.assert_allclose(out.v[over, :2], v[over, :2] * (max_h / speed[over])[:, None])
    np.testing.assert_array_equal(out.v[~over, :2], v[~over, :2])
    np.testing.assert_array_equal(out.v[:, 2], np.clip(v[:, 2], -max_v, max_v))


def test_nonfinite_velocity_held_and_flagged():
    env = wide(altitude_floor=0.0, altitude_ceiling=100.0)
    p = np.array([[0.0, 0.0, 50.0], [1.0, 0.0, 50.0], [2.0, 0.0, 50.0]])
    v = np.array([[math.nan, 0.0, 0.0], [1.0, math.inf, 0.0], [1.0, 0.0, 0.0]])
    out = apply_envelope(p, v, env)
    np.testing.assert_array_equal(out.v, [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(out.clipped[:, Clip.NONFINITE], [True, True, False])
    assert not np.any(out.clipped[:, Clip.NONFINITE + 1 :])


def test_nonfinite_position_is_held():
    env = Envelope(10.0, 3.0, 5.0, 100.0)
    out = apply_envelope(np.array([[math.nan, 0.0, 0.0]]), np.zeros((1, 3)), env)
    assert out.clipped[0, Clip.NONFINITE]
    np.testing.assert_array_equal(out.v, 0.0)


# --------------------------------------------------------------------------- separation


def _pair_bound(p: np.ndarray, u: np.ndarray, env: Envelope) -> tuple[np.ndarray, float]:
    """The separation bound of drone 0 towards drone 1, written out from the SPEC-level
    rule: e towards the neighbour, b = max(r - d_min, 0) / (2 T) + w·e, w the mean velocity."""
    d = p[1] - p[0]
    r = float(np.linalg.norm(d))
    e = d / r
    w = 0.5 * (u[0] + u[1])
    return e, max(r - env.min_separation, 0.0) / (2.0 * env.horizon) + float(w @ e)


@SETTINGS
@given(
    direction=hnp.arrays(np.float64, 3, elements=st.floats(-1.0, 1.0)).filter(
        lambda a: np.linalg.norm(a) > 1e-3
    ),
    gap=st.floats(0.05, 12.0),
    v0=hnp.arrays(np.float64, 3, elements=coord(20.0)),
    u=hnp.arrays(np.float64, (2, 3), elements=coord(5.0)),
    min_sep=st.floats(0.5, 5.0),
    horizon=st.floats(0.2, 3.0),
)
def test_separation_bounds_the_closing_speed_in_the_pairs_frame(
    direction, gap, v0, u, min_sep, horizon
):
    """Drone 0's setpoint closes on drone 1 at most at b; one that already does is kept
    as is, one that does not loses just its excess along e (the nearest safe setpoint)."""
    env = wide(min_separation=min_sep, horizon=horizon)
    p = np.array([[1.0, 2.0, 50.0], [1.0, 2.0, 50.0] + gap * direction / np.linalg.norm(direction)])
    e, b = _pair_bound(p, u, env)
    out = apply_envelope(p, np.array([v0, u[1]]), env, u)
    excess = float(v0 @ e) - b
    scale = 1e-9 * (1.0 + np.abs(v0).max() + np.abs(u).max())
    assert out.v[0] @ e <= b + scale
    if excess > scale:
        np.testing.assert_allclose(out.v[0], v0 - excess * e, atol=scale)
        assert out.clipped[0, Clip.SEPARATION]
    elif excess <= 0:
        np.testing.assert_array_equal(out.v[0], v0)
        assert not out.clipped[0, Clip.SEPARATION]


@SETTINGS
@given(
    gap=st.floats(0.5, 8.0),
    closing=st.floats(0.0, 10.0),
    drift=hnp.arrays(np.float64, 3, elements=coord(5.0)),
    min_sep=st.floats(0.3, 2.0),
)
def test_separation_two_obeying_drones_never_predict_nearer_than_min_separation(
    gap, closing, drift, min_sep
):
    """Head-on at any speed, both drones enveloped: the pair's predicted gap after the
    horizon stays at least min_separation (or, already nearer, does not shrink), to the
    1e-9 m/s by which the stage lets each drone exceed its bound."""
    env = wide(min_separation=min_sep, horizon=1.0)
    p = np.array([[0.0, 0.0, 10.0], [gap, 0.0, 10.0]])
    head_on = np.array([closing, 0.0, 0.0])
    v = np.array([drift + head_on, drift - head_on])
    out = apply_envelope(p, v, env, v)
    predicted = (p[1] + out.v[1] * env.horizon) - (p[0] + out.v[0] * env.horizon)
    assert predicted[0] >= min(gap, min_sep) - 2e-9 * env.horizon - 1e-12


def test_separation_does_not_slow_a_formation_flying_together():
    """Drones translating at 8 m/s in a row 1 m apart: nothing to clip in their frame."""
    p = np.array([[0.0, 0.0, 10.0], [1.0, 0.0, 10.0], [2.0, 0.0, 10.0]])
    v = np.tile([8.0, 0.0, 0.0], (3, 1))
    out = apply_envelope(p, v, wide(min_separation=0.5), v)
    np.testing.assert_array_equal(out.v, v)
    assert not out.clipped[:, Clip.SEPARATION].any()


def test_separation_flees_a_neighbour_that_does_not_obey():
    """A drone at rest with an intruder coming at it at 3 m/s (the intruder's own setpoint
    is not limited: it is not enveloped here) is sent away from it."""
    p = np.array([[0.0, 0.0, 10.0], [2.0, 0.0, 10.0]])
    u = np.array([[0.0, 0.0, 0.0], [-3.0, 0.0, 0.0]])
    out = apply_envelope(p, np.zeros((2, 3)), wide(min_separation=0.5), u)
    assert out.v[0, 0] < -0.5


def test_separation_brakes_a_head_on_pair_in_time():
    """Two point-mass vehicles (the emulator's dynamics: first-order lag, acceleration
    limits) sent head-on at 2 m/s each from 8 m apart with every setpoint enveloped: the
    separation stage alone keeps them apart by nearly min_separation."""
    model = VehicleModel(time_constant=0.3, max_accel_h=5.0, max_accel_v=3.0,
                         max_speed_h=12.0, max_speed_v=4.0)  # fmt: skip
    env = wide(min_separation=0.5, horizon=1.0)
    p = np.array([[0.0, 0.0, 10.0], [8.0, 0.0, 10.0]])
    v = np.array([[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
    wanted = v.copy()
    closest = np.inf
    for _ in range(400):  # 8 s at 50 Hz
        command = apply_envelope(p, wanted, env, v).v
        p, v, _ = vehicle_step(p, v, np.zeros_like(v), command, model, 0.02)
        closest = min(closest, float(np.linalg.norm(p[1] - p[0])))
    assert 0.45 < closest < 0.6


def test_separation_coincident_pair_is_finite_and_split():
    p = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 10.0]])
    v = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    out = apply_envelope(p, v, wide(min_separation=1.0))
    assert np.all(np.isfinite(out.v))
    # the lower index treats the other as lying along +x, the higher along -x
    np.testing.assert_allclose(out.v, [[0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])


def test_separation_no_closing_towards_any_close_neighbour():
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-0.5, 1.0, 0.0]])
    v = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    out = apply_envelope(p, v, wide(min_separation=5.0))
    for m in (1, 2):
        e = (p[m] - p[0]) / np.linalg.norm(p[m] - p[0])
        assert out.v[0] @ e <= 1e-9  # the projections stop within 1e-9 m/s of a bound


def _nearest_by_enumeration(v0: np.ndarray, e: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The nearest point of {v: e·v <= b} to v0 by brute force: the projections of v0 onto
    every intersection of up to three of the planes (and v0 itself), the nearest that
    meets every bound."""
    best, gap = None, np.inf
    for size in range(4):
        for face in itertools.combinations(range(len(b)), size):
            rows = list(face)
            if size:
                gram = e[rows] @ e[rows].T
                if abs(np.linalg.det(gram)) < 1e-9:
                    continue
                point = v0 - e[rows].T @ np.linalg.solve(gram, e[rows] @ v0 - b[rows])
            else:
                point = v0
            if np.all(e @ point - b <= 1e-9) and np.sum((point - v0) ** 2) < gap:
                best, gap = point, float(np.sum((point - v0) ** 2))
    assert best is not None
    return best


@SETTINGS
@given(
    v0=hnp.arrays(np.float64, 3, elements=st.floats(-10, 10)),
    normals=hnp.arrays(np.float64, (6, 3), elements=st.floats(-1, 1)),
    b=hnp.arrays(np.float64, 6, elements=st.floats(0, 5)),
    count=st.integers(1, 6),
)
def test_separation_projection_is_the_nearest_point_meeting_every_bound(v0, normals, b, count):
    """The separation stage's projection is exact: the nearest velocity to the setpoint
    that meets every neighbour's bound (here with a hold meeting them all), equal to a
    brute-force search over the bounds' faces."""
    lengths = np.linalg.norm(normals[:count], axis=1)
    assume(np.all(lengths > 0.1))
    e = normals[:count] / lengths[:, None]
    padded_e = np.zeros((1, count + 1, 3))
    padded_b = np.full((1, count + 1), np.inf)
    padded_e[0, :count], padded_b[0, :count] = e, b[:count]
    got = _project_halfspaces(v0[None], padded_e, padded_b)[0]
    assert np.all(e @ got - b[:count] <= 1e-9)
    np.testing.assert_allclose(got, _nearest_by_enumeration(v0, e, b[:count]), atol=1e-6)
