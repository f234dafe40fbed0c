"""The formation-quality metrics over the run's last window (gcs.metrics.last_window_metrics)
on synthetic flights whose answers are known by construction."""

from __future__ import annotations

import numpy as np

from gcs.metrics import LAST_WINDOW, error_traces, last_window_metrics
from gcs.trajectories import Trajectory

R_A = 2.0
#: A regular tetrahedron's unit vertices: Thomson ratio 1.
TETRA = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3.0)


def _flight(duration: float, radius: np.ndarray, shift: np.ndarray) -> Trajectory:
    """Four drones on a tetrahedron of radius radius(t) around the origin, all shifted by
    shift(t) (T, 3); the commanded centre stays at the origin; sampled at 10 Hz."""
    t = np.arange(0.0, duration + 1e-9, 0.1)
    p = radius[:, None, None] * TETRA[None] + shift[:, None, :]
    zeros = np.zeros((len(t), 3))
    return Trajectory(
        t=t, p=p, v=np.zeros_like(p), v_cmd=np.zeros_like(p), p_c=zeros, p_t=zeros,
        v_t=zeros, sphere=np.ones(4, dtype=bool), clips=np.zeros((len(t), 4), dtype=np.int64),
        obstacle_centres=np.zeros((0, 3)), obstacle_half_extents=np.zeros((0, 3)),
        r_a=R_A, r_d=0.0, margin=0.5, scenario="synthetic",
    )  # fmt: skip


def test_only_the_last_window_counts() -> None:
    """Off the sphere by 1 m until the last 60 s, then on it, trailing the centre 0.2 m."""
    duration = 100.0
    n = round(duration * 10) + 1
    t = np.linspace(0.0, duration, n)
    late = t >= duration - LAST_WINDOW
    radius = np.where(late, R_A, R_A + 1.0)
    shift = np.where(late[:, None], [0.2, 0.0, 0.0], [0.0, 0.0, 0.0])
    traj = _flight(duration, radius, shift)
    m = last_window_metrics(traj, error_traces(traj))
    assert m["last_window"] == LAST_WINDOW
    assert m["last_centroid_offset_mean"] is not None
    np.testing.assert_allclose(m["last_centroid_offset_mean"], 0.2, atol=1e-9)
    # the shift moves the drones off the sphere by at most 0.2 m; none is 1 m off
    assert m["last_sphere_radius_error_p95"] is not None
    assert m["last_sphere_radius_error_p95"] < 0.2 + 1e-9
    assert m["last_thomson_energy_ratio_mean"] is not None
    assert 1.0 <= m["last_thomson_energy_ratio_mean"] < 1.01
    np.testing.assert_allclose(m["last_min_separation"], R_A * np.sqrt(8.0 / 3.0))


def test_a_short_run_is_its_whole_window_and_a_missing_drone_is_unknown() -> None:
    duration = 20.0
    n = round(duration * 10) + 1
    traj = _flight(duration, np.full(n, R_A + 0.5), np.zeros((n, 3)))
    m = last_window_metrics(traj, error_traces(traj))
    assert m["last_window"] == duration
    np.testing.assert_allclose(m["last_sphere_radius_error_mean"], 0.5)
    traj.p[5:, 3] = np.nan  # vehicle 4 stopped reporting
    m = last_window_metrics(traj, error_traces(traj))
    assert m["last_sphere_radius_error_mean"] is None
    assert m["last_centroid_offset_mean"] is None
