"""Unit and property tests of the formation-centre guidance (Lyapunov vector field, SPEC §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.strategies import SETTINGS, coord, vec
from vehicle_link.laws.guidance import GuidanceGains, centre_step, centre_velocity, lyapunov_field

r_d_st = st.floats(0.1, 100.0)
v0_st = st.floats(0.1, 50.0)
k_a_st = st.floats(0.1, 5.0)


def spec_field(x: float, y: float, r_d: float, v0: float, k_a: float) -> tuple[float, float]:
    """SPEC §3's f_xc, f_yc written out in scalars."""
    r = math.hypot(x, y)
    den = r * r + r_d * r_d
    a = (r * r - r_d * r_d) / den
    b = 2.0 * r * r_d / den
    return (-k_a * v0 / r * (x * a + y * b), -k_a * v0 / r * (y * a - x * b))


# --------------------------------------------------------------------------- the field


@SETTINGS
@given(p_c=vec(2), p_t=vec(2), r_d=r_d_st, v0=v0_st, k_a=k_a_st)
def test_field_matches_spec_and_has_constant_magnitude(p_c, p_t, r_d, v0, k_a):
    f = lyapunov_field(p_c, p_t, r_d, v0, k_a)
    assert f.shape == (2,)
    assert np.all(np.isfinite(f))
    assert math.hypot(*f) == pytest.approx(k_a * v0, rel=1e-9)
    x, y = p_c - p_t
    if x == 0.0 and y == 0.0:
        np.testing.assert_array_equal(f, [k_a * v0, 0.0])
    else:
        np.testing.assert_allclose(
            f, spec_field(x, y, r_d, v0, k_a), rtol=1e-9, atol=1e-9 * k_a * v0
        )


@pytest.mark.parametrize("r_d, v0, k_a", [(1.5, 2.0, 1.0), (10.0, 0.5, 3.0)])
def test_field_on_target_points_east(r_d, v0, k_a):
    p = np.array([4.0, -2.0, 7.0])
    np.testing.assert_array_equal(lyapunov_field(p, p[:2], r_d, v0, k_a), [k_a * v0, 0.0])
    # and it is the limit along +x (radially outward)
    near = lyapunov_field(p[:2] + np.array([1e-7, 0.0]), p[:2], r_d, v0, k_a)
    np.testing.assert_allclose(near, [k_a * v0, 0.0], atol=1e-6 * k_a * v0)


def test_field_batched_with_third_coordinate():
    """(..., 3) inputs use only x, y; a batch mixing a centre on the target works."""
    p_t = np.array([1.0, 1.0, 0.0])
    p_c = np.array([[1.0, 1.0, 5.0], [4.0, 1.0, -3.0], [1.0, -2.0, 100.0]])
    f = lyapunov_field(p_c, p_t, 1.5, 2.0, 1.0)
    assert f.shape == (3, 2)
    np.testing.assert_array_equal(f[0], [2.0, 0.0])
    for n in (1, 2):
        x, y = p_c[n, :2] - p_t[:2]
        np.testing.assert_allclose(f[n], spec_field(x, y, 1.5, 2.0, 1.0), rtol=1e-12)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("rel", [(-1e-200, 0.0), (0.0, 1e-310), (3e-161, -4e-161)])
def test_field_tiny_nonzero_offset_points_outward(rel):
    """For r_t << r_d the SPEC formula tends to k_a v0 (x, y) / r_t (radially outward)."""
    rel = np.array(rel)
    f = lyapunov_field(rel, np.zeros(2), 1.5, 2.0, 1.0)
    np.testing.assert_allclose(f, 2.0 * rel / math.hypot(*rel), rtol=1e-6, atol=1e-9)


@SETTINGS
@given(p_c=vec(2), p_t=vec(2), r_d=r_d_st, v0=v0_st, k_a=k_a_st)
def test_lyapunov_function_decreases(p_c, p_t, r_d, v0, k_a):
    """dV/dt = ∇V · f <= 0 for V = (r_t^2 - r_d^2)^2, ∇V = 4 (r_t^2 - r_d^2)(x, y)."""
    x, y = p_c - p_t
    r2 = x * x + y * y
    f = lyapunov_field(p_c, p_t, r_d, v0, k_a)
    grad = 4.0 * (r2 - r_d**2) * np.array([x, y])
    v_dot = float(grad @ f)
    tol = 1e-9 * float(np.linalg.norm(grad)) * k_a * v0
    assert v_dot <= tol
    # and it equals the closed form -4 k_a v0 r_t (r_t^2 - r_d^2)^2 / (r_t^2 + r_d^2)
    r = math.sqrt(r2)
    closed = -4.0 * k_a * v0 * r * (r2 - r_d**2) ** 2 / (r2 + r_d**2)
    assert v_dot == pytest.approx(closed, rel=1e-6, abs=tol)


@SETTINGS
@given(theta=st.floats(-math.pi, math.pi), p_t=vec(2), r_d=r_d_st, v0=v0_st, k_a=k_a_st)
def test_orbit_is_tangential_and_counter_clockwise(theta, p_t, r_d, v0, k_a):
    rel = r_d * np.array([math.cos(theta), math.sin(theta)])
    f = lyapunov_field(p_t + rel, p_t, r_d, v0, k_a)
    rel = (p_t + rel) - p_t  # the offset actually represented
    e_r = rel / np.linalg.norm(rel)
    radial = float(f @ e_r)
    angular = float(e_r[0] * f[1] - e_r[1] * f[0])  # e_r × f
    assert abs(radial) <= 1e-6 * k_a * v0
    assert angular == pytest.approx(k_a * v0, rel=1e-6)


def test_integrated_field_converges_to_orbit():
    """Euler integration (dt = 2 ms) from starts inside, outside and on the target."""
    r_d, v0, k_a, dt = 1.5, 2.0, 1.0, 2e-3
    p_t = np.array([3.0, -1.0])
    starts = np.array([[3.0, -1.0], [13.0, -1.0], [3.1, -1.0], [-20.0, 15.0], [3.0, 0.0]])
    p = starts.copy()
    for _ in range(int(30.0 / dt)):
        p = p + dt * lyapunov_field(p, p_t, r_d, v0, k_a)
    r_t = np.linalg.norm(p - p_t, axis=1)
    np.testing.assert_allclose(r_t, r_d, atol=0.02)
    # the last stretch orbits counter-clockwise
    q = p - p_t
    f = lyapunov_field(p, p_t, r_d, v0, k_a)
    assert np.all(q[:, 0] * f[:, 1] - q[:, 1] * f[:, 0] > 0)


# --------------------------------------------------------------------------- centre command


def gains_st(max_speed: st.SearchStrategy[float] | None = None) -> st.SearchStrategy[GuidanceGains]:
    return st.builds(
        GuidanceGains,
        r_d=r_d_st,
        v0=v0_st,
        k_a=k_a_st,
        max_speed=max_speed if max_speed is not None else st.floats(0.1, 100.0),
        altitude=coord(),
        k_z=st.floats(0.01, 10.0),
        max_climb=st.floats(0.1, 20.0),
    )


@SETTINGS
@given(p_c=vec(3), p_t=vec(2), v_t=vec(2, 50.0), gains=gains_st(st.just(1e9)))
def test_centre_velocity_adds_target_feed_forward(p_c, p_t, v_t, gains):
    v_c = centre_velocity(p_c, p_t, v_t, gains)
    assert v_c.shape == (3,)
    f = lyapunov_field(p_c, p_t, gains.r_d, gains.v0, gains.k_a)
    np.testing.assert_allclose(v_c[:2], f + v_t, rtol=1e-12, atol=1e-12)


@SETTINGS
@given(p_c=vec(3), p_t=vec(2), v_t=vec(2, 50.0), gains=gains_st())
def test_centre_velocity_saturates_horizontally(p_c, p_t, v_t, gains):
    v_c = centre_velocity(p_c, p_t, v_t, gains)
    wanted = lyapunov_field(p_c, p_t, gains.r_d, gains.v0, gains.k_a) + v_t
    speed = math.hypot(*v_c[:2])
    assert speed <= gains.max_speed * (1 + 1e-12)
    if math.hypot(*wanted) <= gains.max_speed:
        np.testing.assert_array_equal(v_c[:2], wanted)
    else:
        assert speed == pytest.approx(gains.max_speed, rel=1e-12)
        np.testing.assert_allclose(
            v_c[:2], wanted * (speed / math.hypot(*wanted)), rtol=1e-9, atol=1e-12
        )


@SETTINGS
@given(p_c=vec(3), p_t=vec(2), v_t=vec(2, 50.0), gains=gains_st())
def test_centre_velocity_holds_altitude(p_c, p_t, v_t, gains):
    vz = centre_velocity(p_c, p_t, v_t, gains)[2]
    error = gains.altitude - p_c[2]
    assert abs(vz) <= gains.max_climb
    assert np.sign(vz) == np.sign(error)
    assert vz == pytest.approx(
        max(-gains.max_climb, min(gains.max_climb, gains.k_z * error)), rel=1e-12
    )


def test_centre_velocity_batched_and_centre_on_target():
    gains = GuidanceGains(r_d=1.5, v0=2.0, k_a=1.0, max_speed=10.0, altitude=20.0)
    p_c = np.array([[0.0, 0.0, 20.0], [5.0, 0.0, 10.0], [0.0, 5.0, 30.0]])
    v_c = centre_velocity(p_c, np.zeros(2), np.array([1.0, -1.0]), gains)
    assert v_c.shape == (3, 3)
    np.testing.assert_allclose(v_c[0], [3.0, -1.0, 0.0])
    np.testing.assert_allclose(v_c[1, 2], 1.0)
    np.testing.assert_allclose(v_c[2, 2], -1.0)
    for n in range(3):
        np.testing.assert_allclose(v_c[n], centre_velocity(p_c[n], np.zeros(2), [1.0, -1.0], gains))


@pytest.mark.parametrize(
    "field, value",
    [
        ("r_d", 0.0),
        ("v0", -1.0),
        ("k_a", 0.0),
        ("max_speed", math.nan),
        ("k_z", 0.0),
        ("max_climb", -2.0),
        ("altitude", math.inf),
    ],
)
def test_guidance_gains_reject_bad_values(field, value):
    kwargs = {"r_d": 1.5, "v0": 2.0, "k_a": 1.0, "max_speed": 5.0, "altitude": 10.0}
    kwargs[field] = value
    with pytest.raises(ValueError, match=field):
        GuidanceGains(**kwargs)


# --------------------------------------------------------------------------- centre step

ORBIT_GAINS = GuidanceGains(r_d=1.5, v0=1.5, k_a=1.0, max_speed=8.0, altitude=10.0)


@SETTINGS
@given(theta=st.floats(-math.pi, math.pi))
def test_centre_step_acceleration_on_the_orbit_is_centripetal(theta: float) -> None:
    """On r_t = r_d the centre circles the target at k_a v0: a_c = (k_a v0)^2 / r_d inwards."""
    e = np.array([math.cos(theta), math.sin(theta)])
    p_t = np.array([3.0, -2.0])
    p_c = np.array([*(p_t + ORBIT_GAINS.r_d * e), ORBIT_GAINS.altitude])
    step = centre_step(p_c, p_t, np.zeros(2), ORBIT_GAINS, dt=0.02)
    speed = ORBIT_GAINS.k_a * ORBIT_GAINS.v0
    np.testing.assert_allclose(step.a_c[:2], -(speed**2 / ORBIT_GAINS.r_d) * e, atol=1e-5)
    assert step.a_c[2] == 0.0
    np.testing.assert_allclose(step.v_c, centre_velocity(p_c, p_t, np.zeros(2), ORBIT_GAINS))


def test_centre_step_acceleration_matches_finite_difference_of_the_flow() -> None:
    """a_c is dv_c/dt along the centre's motion, also for a moving target."""
    p_c, p_t, v_t = np.array([7.0, 1.0, 8.0]), np.array([0.0, 0.0]), np.array([1.0, -0.5])
    step = centre_step(p_c, p_t, v_t, ORBIT_GAINS, dt=0.01)
    h = 1e-4
    later = centre_velocity(p_c + h * step.v_c, p_t + h * v_t, v_t, ORBIT_GAINS)
    np.testing.assert_allclose(step.a_c, (later - step.v_c) / h, atol=1e-3)


def test_virtual_centre_integration_keeps_the_orbit() -> None:
    """RK2 integration of the virtual centre at 50 Hz stays on r_d to well under a millimetre."""
    p_t, v_t = np.array([0.0, 0.0]), np.array([2.0, -2.0])
    p_c = np.array([0.0, ORBIT_GAINS.r_d, ORBIT_GAINS.altitude])
    dt = 0.02
    for k in range(3000):
        p_c = centre_step(p_c, p_t + k * dt * v_t, v_t, ORBIT_GAINS, dt).p_next
    r_t = np.hypot(*(p_c[:2] - (p_t + 3000 * dt * v_t)))
    assert abs(r_t - ORBIT_GAINS.r_d) < 1e-3
