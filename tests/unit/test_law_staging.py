"""Staging laws: the flight to the start position and the "staged" test."""

from __future__ import annotations

import numpy as np
from hypothesis import given

from tests.strategies import SETTINGS, vec
from vehicle_link.control import AUTOPILOT_POSITION_GAIN
from vehicle_link.laws.staging import (
    STAGED_SPEED,
    STATION_GAIN,
    STATION_INTEGRAL_GAIN,
    STATION_INTEGRAL_RADIUS,
    STATION_INTEGRAL_SPEED,
    STATION_SPEED,
    held_motion,
    staged,
    station_integral,
    station_reference,
    station_velocity,
)


@given(vec((6, 3), 50.0), vec((6, 3), 50.0))
@SETTINGS
def test_station_velocity_points_at_the_station_and_is_bounded(p, station):
    v = station_velocity(p, station)
    offset = station - p
    assert np.all(np.linalg.norm(v, axis=1) <= STATION_SPEED * (1 + 1e-12))
    np.testing.assert_allclose(np.cross(v, offset), 0.0, atol=1e-9 * (1 + np.abs(offset).max()))
    assert np.all(np.einsum("ij,ij->i", v, offset) >= 0.0)
    near = np.linalg.norm(offset, axis=1) * STATION_GAIN < STATION_SPEED
    np.testing.assert_allclose(v[near], STATION_GAIN * offset[near])  # slows on arrival


def test_staged_needs_both_nearness_and_rest():
    station = np.array([[0.0, 0.0, 10.0]] * 4)
    p = station + np.array([[0.05, 0, 0], [0.2, 0, 0], [0.05, 0, 0], [0.0, 0, 0]])
    v = np.array([[0.0, 0, 0], [0.0, 0, 0], [2 * STAGED_SPEED, 0, 0], [0.5 * STAGED_SPEED, 0, 0]])
    np.testing.assert_array_equal(staged(p, v, station, 0.1), [True, False, False, True])


def test_a_wide_tolerance_admits_the_speed_the_hold_flies_at_its_edge():
    """At 0.6 m (PX4 SIH's) a drone is staged up to K_p · 0.6 m/s, the hold's speed at the
    tolerance's edge, not faster: its estimate wanders at up to that speed while it hovers."""
    station = np.zeros((3, 3))
    edge = STATION_GAIN * 0.6
    p = np.array([[0.5, 0, 0], [0.5, 0, 0], [0.7, 0, 0]])
    v = np.array([[0, 0.99 * edge, 0], [0, 1.01 * edge, 0], [0.0, 0, 0]])
    np.testing.assert_array_equal(staged(p, v, station, 0.6), [True, False, False])
    assert edge > STAGED_SPEED  # the tolerance, not the floor, sets the speed here


def _hold(
    bias: np.ndarray,
    integral: bool,
    seconds: float = 30.0,
    dt: float = 0.05,
    by_position: bool = False,
):
    """A point mass at its station's side whose autopilot flies the commanded velocity
    minus `bias` (it tracks a biased velocity estimate): where the hold leaves it. By
    position: the autopilot is sent `station_reference` and flies its position loop,
    AUTOPILOT_POSITION_GAIN (r - p)."""
    station = np.array([[0.0, 0.0, 10.0]])
    p, summed = station + np.array([[0.4, 0.0, 0.0]]), np.zeros((1, 3))
    for _ in range(int(seconds / dt)):
        if by_position:
            v = AUTOPILOT_POSITION_GAIN * (station_reference(station, summed) - p)
        else:
            v = station_velocity(p, station, summed if integral else None)
        if integral:
            summed = station_integral(summed, p, station, dt)
        p = p + (v - bias) * dt
    return np.linalg.norm(p - station)


def test_the_integral_removes_the_offset_of_a_biased_velocity_loop():
    """K_p alone holds bias / K_p off the station (0.35 m for 0.35 m/s, PX4 SIH's EKF seen
    after the climb); with the integral the offset goes."""
    bias = np.array([[0.35, 0.0, 0.0]])
    assert abs(_hold(bias, integral=False) - 0.35 / STATION_GAIN) < 1e-3
    assert _hold(bias, integral=True) < 0.01


def test_the_autopilot_position_loop_flies_the_same_hold_on_the_station_reference():
    """Sent as a position (`station_reference`), the hold is the same law, its
    proportional part flown by the autopilot's own position loop."""
    assert AUTOPILOT_POSITION_GAIN == STATION_GAIN
    bias = np.array([[0.3, -0.2, 0.0]])
    for seconds in (1.0, 5.0, 30.0):
        by_velocity = _hold(bias, integral=True, seconds=seconds)
        by_position = _hold(bias, integral=True, seconds=seconds, by_position=True)
        assert abs(by_velocity - by_position) < 1e-9
    assert _hold(bias, integral=True, by_position=True) < 0.01


def test_the_integral_is_bounded_and_sums_only_near_the_station():
    station = np.zeros((3, 3))
    p = np.array([[0.1, 0.0, 0.0], [2 * STATION_INTEGRAL_RADIUS, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    summed = np.ones((3, 3))
    out = station_integral(summed, p, station, 0.5)
    np.testing.assert_allclose(out[0], [1.0 - 0.05, 1.0, 1.0])
    np.testing.assert_array_equal(out[1:], 1.0)  # far away, or no position: kept
    for _ in range(1000):
        out = station_integral(out, p, station, 1.0)
    bound = STATION_INTEGRAL_SPEED / STATION_INTEGRAL_GAIN
    assert np.linalg.norm(out[0]) <= bound * (1 + 1e-12)


def test_held_motion_reads_the_speed_off_the_positions():
    t = np.linspace(0.0, 1.0, 11)
    p = np.array([0.0, 0.0, 10.0]) + np.outer(t, [0.3, -0.1, 0.0])
    mean, v = held_motion(t, p)
    np.testing.assert_allclose(mean, [0.15, -0.05, 10.0])
    np.testing.assert_allclose(v, [0.3, -0.1, 0.0], atol=1e-12)
    np.testing.assert_array_equal(held_motion(t[:1], p[:1])[1], 0.0)
