"""Anchored setpoints: velocity setpoints that carry the position they lead to
(`anchored_reference`, `released`), so that the autopilot's own position loop takes out
what its velocity control misses (docs/autopilots.md, PX4)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gcs.metrics import compute_metrics
from gcs.simulate import SimOptions, simulate
from vehicle_link.control import AUTOPILOT_POSITION_GAIN, anchored_reference, released
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import VehicleModel


def test_the_reference_moves_with_the_setpoints_and_is_re_anchored_when_too_far() -> None:
    reference = np.array([[0.0, 0.0, 10.0], [5.0, 0.0, 10.0]])
    p = np.array([[0.1, 0.0, 10.0], [5.0, 0.9, 10.0]])
    v = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    out = anchored_reference(reference, p, v, 0.5, 1.0)
    # row 0: half a second at 1 m/s east, 0.4 m from the vehicle: kept
    np.testing.assert_allclose(out[0], [0.5, 0.0, 10.0])
    # row 1: 1.4 m from the vehicle: re-anchored at it
    np.testing.assert_allclose(out[1], p[1])
    single = anchored_reference(reference[0], p[0], v[0], 0.5, 1.0)
    np.testing.assert_allclose(single, out[0])


def test_steered_rows_and_rows_the_envelope_would_change_are_released() -> None:
    reference = np.array([[1.0, 0.0, 10.0], [0.5, 0.0, 10.0], [10.5, 0.0, 10.0]])
    p = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 10.0], [10.0, 0.0, 10.0]])
    v = np.zeros((3, 3))
    flown: list[np.ndarray] = []

    def clipped(f: np.ndarray) -> np.ndarray:
        flown.append(f)
        return np.array([False, False, True])  # row 2's flown velocity leaves the envelope

    out = released(reference, p, v, np.array([True, False, False]), clipped)
    np.testing.assert_allclose(flown[0], AUTOPILOT_POSITION_GAIN * (reference - p))
    np.testing.assert_allclose(out[0], p[0])  # steered by avoidance or the envelope
    np.testing.assert_allclose(out[1], reference[1])
    np.testing.assert_allclose(out[2], p[2])


def test_anchor_is_validated() -> None:
    with pytest.raises(ValueError, match="anchor"):
        VehicleModel(anchor=0.0)
    with pytest.raises(ValueError, match="anchor: not with max_jerk"):
        VehicleModel(anchor=1.0, max_jerk=5.0)


def test_anchored_setpoints_hold_a_pushed_formation_closer() -> None:
    """Vehicles pushed about as PX4 SIH's estimator pushes them (the px4-sih profile's
    gusts): with anchored setpoints the formation keeps its shape and its centre better,
    and no closer approach, in `swarm sim` (the same functions as the agents)."""
    scenario = load_scenario("paper-1")
    pushed = dataclasses.replace(
        scenario.vehicle, profile="px4-sih", response_delay=0.2, time_constant=0.22,
        wind_sigma=0.3, wind_tau=4.0, tracking_lag=0.2,
    )  # fmt: skip
    runs = {}
    for anchor in (None, 1.0):
        mission = dataclasses.replace(scenario, vehicle=dataclasses.replace(pushed, anchor=anchor))
        trajectory = simulate(mission, SimOptions(duration=90.0, seed=3))
        runs[anchor] = compute_metrics(trajectory, mission.metrics)
    free, anchored = runs[None], runs[1.0]
    assert anchored["last_thomson_energy_ratio_mean"] < free["last_thomson_energy_ratio_mean"]
    assert anchored["last_centroid_offset_mean"] < free["last_centroid_offset_mean"]
    assert anchored["min_separation"] > scenario.envelope.min_separation
