"""The search pattern (pure): bounded speed, radius growth up to the maximum, continuity,
and the radius schedule itself."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.search import search_radius, search_start_radius, search_step
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import TargetLostConfig

SCENARIO = load_scenario("paper-1")
GAINS = SCENARIO.guidance  # r_d 1.5 m, field speed k_a v0 = 1.5 m/s
PATTERN = TargetLostConfig(behaviour="search", growth=0.3, max_radius=10.0)
ANCHOR = np.array([5.0, 5.0])
DT = 0.05


def _fly(start: np.ndarray, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, centres (n, 3) and commanded velocities (n, 3) of a virtual centre flying
    the pattern from `start`."""
    r0 = search_start_radius(start, ANCHOR, GAINS)
    centre, ts, ps, vs = start.astype(float), [], [], []
    for k in range(round(seconds / DT)):
        step = search_step(centre, ANCHOR, k * DT, r0, GAINS, PATTERN, DT)
        ts.append(k * DT)
        ps.append(centre)
        vs.append(step.v_c)
        centre = step.p_next
    return np.array(ts), np.array(ps), np.array(vs)


def test_radius_grows_at_the_rate_up_to_the_maximum() -> None:
    assert search_radius(0.0, 1.5, PATTERN) == 1.5
    assert search_radius(10.0, 1.5, PATTERN) == pytest.approx(4.5)
    assert search_radius(1e4, 1.5, PATTERN) == 10.0
    assert search_radius(-1.0, 1.5, PATTERN) == 1.5  # never before the start
    assert search_radius(5.0, 12.0, PATTERN) == 12.0  # outside the maximum: no jump inwards
    # the start radius is the centre's distance, at least r_d
    assert search_start_radius(np.array([5.0, 5.0, 10.0]), ANCHOR, GAINS) == GAINS.r_d
    assert search_start_radius(np.array([9.0, 8.0, 10.0]), ANCHOR, GAINS) == pytest.approx(5.0)


def test_centre_spirals_out_at_bounded_speed_and_settles_on_the_largest_circle() -> None:
    t, p, v = _fly(np.array([ANCHOR[0] + GAINS.r_d, ANCHOR[1], GAINS.altitude]), 120.0)
    speed = np.hypot(v[:, 0], v[:, 1])
    assert speed.max() <= GAINS.k_a * GAINS.v0 + 1e-9  # the field's speed, no target motion
    radius = np.hypot(*(p[:, :2] - ANCHOR).T)
    desired = np.array([search_radius(x, GAINS.r_d, PATTERN) for x in t])
    # the radius follows the growing circle with a bounded lag (growth·r / field speed)
    lag_bound = PATTERN.growth * PATTERN.max_radius / (GAINS.k_a * GAINS.v0)
    assert np.all(np.abs(radius - desired) <= lag_bound + 0.1)
    per_second = radius[:: round(1 / DT)]
    assert np.all(np.diff(per_second) >= -1e-3)  # an outward spiral: never back inwards
    assert radius[t > 20.0].min() > 5.0
    assert abs(radius[-1] - PATTERN.max_radius) < 0.05
    # it keeps moving round the circle (a search, not a stop)
    assert speed[-1] == pytest.approx(GAINS.k_a * GAINS.v0)


def test_pattern_is_continuous() -> None:
    _, p, v = _fly(np.array([ANCHOR[0] + 0.5, ANCHOR[1] - 0.3, GAINS.altitude]), 60.0)
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert step.max() <= (GAINS.k_a * GAINS.v0 + GAINS.max_climb) * DT
    dv = np.linalg.norm(np.diff(v, axis=0), axis=1)
    # no velocity jump: a multirotor's acceleration follows it
    assert dv.max() <= SCENARIO.vehicle.max_accel_h * DT
