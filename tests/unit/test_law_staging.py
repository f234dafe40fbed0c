"""Staging laws: the flight to the start position and the "staged" test."""

from __future__ import annotations

import numpy as np
from hypothesis import given

from tests.strategies import SETTINGS, vec
from vehicle_link.laws.staging import (
    STAGED_SPEED,
    STATION_GAIN,
    STATION_SPEED,
    staged,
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
