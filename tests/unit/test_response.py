"""The response numbers read off synthetic tracks (vehicle_link.response)."""

from __future__ import annotations

import math

import numpy as np

from vehicle_link import response

DT = 0.05


def _track(v_of_t: object, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t, p, v of a vehicle flying v_of_t(t) (ENU m/s), integrated from the origin."""
    t = np.arange(0.0, seconds, DT)
    v = np.array([v_of_t(x) for x in t])  # type: ignore[operator]
    p = np.cumsum(v * DT, axis=0)
    return t, p, v


def test_rise_times_of_a_ramp() -> None:
    # a step at 1 s answered by a 2 s linear ramp to 3 m/s north
    t, _, v = _track(lambda x: (0.0, 3.0 * min(max(x - 1.0, 0.0) / 2.0, 1.0), 0.0), 5.0)
    t10, t90 = response.rise_times(t, v, 1.0, np.array([0.0, 3.0, 0.0]))
    assert math.isclose(t10, 0.2, abs_tol=DT) and math.isclose(t90, 1.8, abs_tol=DT)


def test_a_step_never_reached_is_nan() -> None:
    t, _, v = _track(lambda x: (1.0, 0.0, 0.0), 3.0)
    t10, t90 = response.rise_times(t, v, 0.0, np.array([3.0, 0.0, 0.0]))
    assert t10 == 0.0 and math.isnan(t90)


def test_climb_descent_and_takeoff_time() -> None:
    # 2 s on the ground, a climb at 1 m/s to 5 m, then a hover
    t, p, _ = _track(lambda x: (0.0, 0.0, 1.0 if 2.0 <= x < 7.0 else 0.0), 10.0)
    h = response.heights(p)
    assert math.isclose(response.mean_rate(t, h, 1.0, 4.0), 1.0, rel_tol=0.05)
    assert math.isclose(response.takeoff_time(t, h, 0.0, 5.0), 2.0 + 4.75, abs_tol=2 * DT)
    t, p, _ = _track(lambda x: (0.0, 0.0, -0.5 if x < 10.0 else 0.0), 12.0)
    h = response.heights(p) + 5.0
    assert math.isclose(response.mean_rate(t, h, 4.0, 1.0), 0.5, rel_tol=0.05)


def test_hover_drift_is_the_farthest_wander() -> None:
    t, p, _ = _track(lambda x: (0.2 * math.cos(x), 0.0, 0.0), 2 * math.pi)
    drift = response.hover_drift(t, p, 0.0, 2 * math.pi)
    assert math.isclose(drift, 0.2, rel_tol=0.05)  # x = 0.2 sin(t): at most 0.2 m off
    assert math.isnan(response.hover_drift(t, p, 100.0, 200.0))


def test_stop_waits_for_the_position_to_stay_still() -> None:
    # 3 m/s east for 1 s after the last setpoint at 2 s, then braking at 3 m/s² to rest
    def v(x: float) -> tuple[float, float, float]:
        return (3.0 if x < 3.0 else max(3.0 - 3.0 * (x - 3.0), 0.0), 0.0, 0.0)

    t, p, _ = _track(v, 10.0)
    stop_s, distance = response.stop(t, p, 2.0)
    # still once what is left of the brake, (3 - 3 s)²/6 m, fits STILL_RADIUS: s = 0.55 s
    assert math.isclose(stop_s, 1.0 + 0.553, abs_tol=DT)
    assert math.isclose(distance, 3.0 + 1.5 - response.STILL_RADIUS, abs_tol=0.05)


def test_a_vehicle_that_never_stops_has_no_stop() -> None:
    t, p, _ = _track(lambda x: (1.0, 0.0, 0.0), 5.0)
    assert all(math.isnan(x) for x in response.stop(t, p, 1.0))
