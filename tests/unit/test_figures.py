"""The run figure: a PNG of the documented pixel size for ordinary and degenerate runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread

from gcs.figures import DPI, SIZE_IN, render_run_figure
from gcs.metrics import compute_metrics
from gcs.trajectories import Trajectory
from vehicle_link.mission.schema import MetricsConfig

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def make_trajectory(
    n: int,
    t_len: int,
    *,
    obstacles: int = 0,
    leader: bool = False,
    target_velocity: tuple[float, float] = (0.0, 0.0),
) -> Trajectory:
    """Drones spread on a sphere of radius 2 around a centre orbiting a target at r_d = 1.5."""
    t = np.linspace(0.0, 30.0, t_len)
    p_t = np.zeros((t_len, 3))
    p_t[:, :2] = np.outer(t, target_velocity)
    phase = 0.3 * t
    p_c = p_t + np.stack([1.5 * np.cos(phase), 1.5 * np.sin(phase), np.full(t_len, 10.0)], -1)
    k = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1 - 2 * k / n), np.pi * (1 + 5**0.5) * k
    dirs = np.stack(
        [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], -1
    )
    p = p_c[:, None, :] + 2.0 * dirs[None] * (1 + np.exp(-t)[:, None, None])
    sphere = np.ones(n, dtype=bool)
    if leader:
        sphere[0] = False
        p[:, 0] = p_c
    v = np.asarray(np.gradient(p, t, axis=0))
    return Trajectory(
        t=t,
        p=p,
        v=v,
        v_cmd=v,
        p_c=p_c,
        p_t=p_t,
        v_t=np.asarray(np.gradient(p_t, t, axis=0)),
        sphere=sphere,
        clips=np.zeros((t_len, n), dtype=np.int64),
        obstacle_centres=np.tile([6.0, 4.0, 10.0], (obstacles, 1)) + np.arange(obstacles)[:, None],
        obstacle_half_extents=np.tile([1.0, 2.0, 3.0], (obstacles, 1)),
        r_a=2.0,
        r_d=1.5,
        margin=0.5,
        scenario="synthetic",
    )


CASES: dict[str, dict[str, Any]] = {
    "four-drones-one-obstacle": {"n": 4, "t_len": 300, "obstacles": 1},
    "moving-target-leader-two-obstacles": {
        "n": 5,
        "t_len": 200,
        "obstacles": 2,
        "leader": True,
        "target_velocity": (0.5, -0.5),
    },
    "one-leader-two-samples": {"n": 1, "t_len": 2, "leader": True},
    "one-drone-two-samples": {"n": 1, "t_len": 2},
    "no-tabulated-ratio": {"n": 101, "t_len": 20},
}


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_render_run_figure_writes_png_of_expected_size(
    tmp_path: Path, case: dict[str, Any]
) -> None:
    traj = make_trajectory(**case)
    metrics = compute_metrics(traj, MetricsConfig())
    out = tmp_path / "figure.png"
    render_run_figure(traj, metrics, out)
    assert out.read_bytes()[:8] == PNG_SIGNATURE
    image = imread(out)
    assert image.shape[:2] == (round(SIZE_IN[1] * DPI), round(SIZE_IN[0] * DPI))


def test_missing_metrics_and_settle_time_are_tolerated(tmp_path: Path) -> None:
    out = tmp_path / "figure.png"
    render_run_figure(make_trajectory(3, 50), {"settle_time": None}, out)
    assert out.read_bytes()[:8] == PNG_SIGNATURE
