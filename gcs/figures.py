"""One summary figure of a run (PNG), drawn with matplotlib's Agg canvas (no pyplot, no display).

All positions are in the mission frame (local ENU: x east, y north, z up), metres; times in s.

(a) Top view (x, y), equal aspect: target ground-truth path with start/end markers, formation
    centre path, every drone's path and final position (a leader drawn as a black star),
    obstacle rectangles (grey) with their avoidance ellipses including the margin (dashed), and
    the desired orbit circle of radius r_d around the target's final position (dotted).
(b) 3-D view of the final part of the run (the last 20 %, shortened to the tail in which the
    centre stays within 3 r_a of its final position): drone paths, the final formation (edges
    between sphere members) and the sphere of radius r_a around the final centre (wireframe).
(b') Side view: along-track distance (projection on the target's net direction of travel, or
    x east when the target hardly moves) against altitude z, with the obstacle boxes.
(c) Errors against time, log scale: orbit-radius error |r_t - r_d| and the largest
    sphere-radius error over the members.
(d) Thomson energy ratio as E/E_min - 1 (log scale, clipped at 1e-6), and below it the minimum
    inter-drone distance and, with obstacles, the minimum drone-to-box clearance (< 0: inside).
The settle time, when there is one, is a vertical line in (c) and (d).
"""

from __future__ import annotations

from collections.abc import Mapping
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Ellipse, Rectangle

from gcs.metrics import error_traces
from gcs.trajectories import Array, Trajectory
from vehicle_link.laws.avoidance import Obstacles, box_signed_distance, obstacle_ellipse

SIZE_IN = (16.0, 10.0)
DPI = 120
LOG_FLOOR = 1e-6
TAIL = 0.2


def _fmt(value: Any, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def _colours(n: int) -> list[Any]:
    cmap = colormaps["tab10" if n <= 10 else "turbo"]
    return [cmap(i if n <= 10 else i / max(n - 1, 1)) for i in range(n)]


def _title(traj: Trajectory, m: Mapping[str, Any]) -> str:
    settle = m.get("settle_time")
    return (
        f"{traj.scenario}: N = {traj.p.shape[1]}, "
        f"orbit error mean {_fmt(m.get('orbit_radius_error_mean'), '.3f', ' m')}, "
        f"E/E_min {_fmt(m.get('thomson_energy_ratio'), '.4f')}, "
        f"min separation {_fmt(m.get('min_separation'), '.2f', ' m')}, "
        f"settle time {'not settled' if settle is None else f'{settle:.1f} s'}"
    )


def _top_view(ax: Axes, traj: Trajectory, colours: list[Any]) -> None:
    for k, (c, h) in enumerate(zip(traj.obstacle_centres, traj.obstacle_half_extents, strict=True)):
        a, b = obstacle_ellipse(h[None], traj.margin)[0]
        ax.add_patch(
            Rectangle(
                (c[0] - h[0], c[1] - h[1]),
                2 * h[0],
                2 * h[1],
                fc="0.6",
                ec="0.3",
                label="obstacle" if k == 0 else None,
            )
        )
        ax.add_patch(
            Ellipse(
                (c[0], c[1]),
                2 * a,
                2 * b,
                fill=False,
                ls="--",
                ec="0.3",
                label="avoidance ellipse (+margin)" if k == 0 else None,
            )
        )
    pt = traj.p_t
    ax.add_patch(
        Circle(
            (pt[-1, 0], pt[-1, 1]),
            traj.r_d,
            fill=False,
            ls=":",
            ec="k",
            lw=1.2,
            label=f"desired orbit r_d = {traj.r_d:g} m",
        )
    )
    ax.plot(pt[:, 0], pt[:, 1], "r-", lw=1.5, label="target (ground truth)")
    ax.plot(*pt[0, :2], "ro", ms=7, mfc="w", label="target start")
    ax.plot(*pt[-1, :2], "rs", ms=7, label="target end")
    ax.plot(traj.p_c[:, 0], traj.p_c[:, 1], "k--", lw=1.0, label="formation centre")
    n = traj.p.shape[1]
    for i in range(n):
        leader = not traj.sphere[i]
        name = "leader" if leader else (f"drone {i}" if n <= 8 else ("drones" if i == 0 else None))
        ax.plot(traj.p[:, i, 0], traj.p[:, i, 1], color=colours[i], lw=0.8, alpha=0.85, label=name)
        ax.plot(
            *traj.p[-1, i, :2],
            marker="*" if leader else "o",
            color=colours[i],
            ms=12 if leader else 6,
            mec="k",
            mew=0.6,
            ls="none",
        )
    ax.set(xlabel="x east (m)", ylabel="y north (m)", title="(a) top view, mission ENU")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, framealpha=0.85)


def _tail_start(traj: Trajectory) -> int:
    t_len = len(traj.t)
    far = np.linalg.norm(traj.p_c - traj.p_c[-1], axis=1) > 3 * traj.r_a
    last_far = int(np.nonzero(far)[0][-1]) + 1 if far.any() else 0
    return min(max(int(t_len * (1 - TAIL)), last_far), t_len - 1)


def _view_3d(ax: Any, traj: Trajectory, colours: list[Any]) -> None:
    s = _tail_start(traj)
    p, centre = traj.p[s:], traj.p_c[-1]
    for i in range(p.shape[1]):
        ax.plot(p[:, i, 0], p[:, i, 1], p[:, i, 2], color=colours[i], lw=0.8)
        ax.scatter(
            *p[-1, i],
            color="k" if not traj.sphere[i] else colours[i],
            marker="*" if not traj.sphere[i] else "o",
            s=80 if not traj.sphere[i] else 30,
        )
    members = p[-1, traj.sphere]
    for a, b in combinations(range(len(members)) if len(members) <= 12 else [], 2):
        ax.plot(*np.stack([members[a], members[b]]).T, color="0.35", lw=0.6)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
    r = traj.r_a
    ax.plot_wireframe(
        centre[0] + r * np.cos(u) * np.sin(v),
        centre[1] + r * np.sin(u) * np.sin(v),
        centre[2] + r * np.cos(v),
        color="0.6",
        lw=0.4,
        alpha=0.6,
    )
    ax.scatter(*centre, color="k", marker="+", s=60)
    half = 1.05 * max(1.2 * r, float(np.max(np.abs(p - centre))), 1e-3)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set(xlabel="x east (m)", ylabel="y north (m)", zlabel="z up (m)")
    ax.set_title(f"(b) final {traj.t[-1] - traj.t[s]:.1f} s, sphere r_a = {r:g} m", fontsize=10)


def _side_view(ax: Axes, traj: Trajectory, colours: list[Any]) -> None:
    d = traj.p_t[-1, :2] - traj.p_t[0, :2]
    along = float(np.hypot(*d)) > 1.0
    u = d / np.hypot(*d) if along else np.array([1.0, 0.0])
    for c, h in zip(traj.obstacle_centres, traj.obstacle_half_extents, strict=True):
        w = abs(h[0] * u[0]) + abs(h[1] * u[1])
        ax.add_patch(Rectangle((c[:2] @ u - w, c[2] - h[2]), 2 * w, 2 * h[2], fc="0.6", ec="0.3"))
    ax.plot(traj.p_t[:, :2] @ u, traj.p_t[:, 2], "r-", lw=1.5)
    ax.plot(traj.p_c[:, :2] @ u, traj.p_c[:, 2], "k--", lw=1.0)
    for i in range(traj.p.shape[1]):
        ax.plot(traj.p[:, i, :2] @ u, traj.p[:, i, 2], color=colours[i], lw=0.8)
    bearing = np.degrees(np.arctan2(u[0], u[1])) % 360
    label = f"along-track distance (m), bearing {bearing:.0f}°" if along else "x east (m)"
    ax.set(xlabel=label, ylabel="z up (m)", title="(b') side view")
    ax.grid(alpha=0.3)


def _time_series(traj: Trajectory) -> tuple[Array | None, Array | None]:
    """Minimum inter-drone distance (T,) and minimum obstacle clearance (T,), None if n/a."""
    t_len, n = traj.p.shape[:2]
    sep = None
    if n >= 2:
        i, j = np.triu_indices(n, k=1)
        sep = np.min(np.linalg.norm(traj.p[:, i] - traj.p[:, j], axis=-1), axis=1)
    clear = None
    if traj.obstacle_centres.shape[0] > 0:
        obs = Obstacles(traj.obstacle_centres, traj.obstacle_half_extents)
        clear = box_signed_distance(traj.p.reshape(-1, 3), obs).reshape(t_len, -1).min(axis=1)
    return sep, clear


def _mark_settle(axes: list[Axes], settle: float | None) -> None:
    for ax in axes:
        if settle is not None:
            ax.axvline(settle, color="g", ls="-.", lw=1.0, label=f"settled at {settle:.1f} s")
        ax.grid(alpha=0.3, which="both" if ax.get_yscale() == "log" else "major")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)


def render_run_figure(traj: Trajectory, metrics: Mapping[str, Any], out_path: Path) -> None:
    """Write the run's summary figure (panels as in the module docstring) as a PNG."""
    fig = Figure(figsize=SIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    fig.suptitle(_title(traj, metrics), fontsize=12)
    grid = fig.add_gridspec(2, 3, width_ratios=(1.3, 1.0, 1.1))
    colours = [
        "k" if not member else c
        for c, member in zip(_colours(traj.p.shape[1]), traj.sphere, strict=True)
    ]
    _top_view(fig.add_subplot(grid[:, 0]), traj, colours)
    _view_3d(fig.add_subplot(grid[0, 1], projection="3d"), traj, colours)
    _side_view(fig.add_subplot(grid[1, 1]), traj, colours)

    t, traces = traj.t, error_traces(traj)
    ax_err = fig.add_subplot(grid[0, 2])
    ax_err.semilogy(t, np.maximum(traces.orbit, LOG_FLOOR), "k-", lw=1.0, label="orbit |r_t - r_d|")
    if traces.sphere.shape[1] > 0:
        ax_err.semilogy(
            t,
            np.maximum(traces.sphere.max(axis=1), LOG_FLOOR),
            "b-",
            lw=1.0,
            label="sphere, max over members",
        )
    ax_err.set(ylabel="error (m)", title="(c) orbit and sphere radius errors")

    lower = grid[1, 2].subgridspec(2, 1)
    ax_ratio = fig.add_subplot(lower[0], sharex=ax_err)
    if traces.ratio is not None:
        ax_ratio.semilogy(
            t, np.maximum(traces.ratio - 1.0, LOG_FLOOR), "m-", lw=1.0, label="E/E_min - 1"
        )
    else:
        ax_ratio.text(
            0.5, 0.5, "Thomson ratio n/a", ha="center", va="center", transform=ax_ratio.transAxes
        )
    ax_ratio.set(ylabel="E/E_min - 1", title="(d) Thomson energy ratio and clearances")

    ax_dist = fig.add_subplot(lower[1], sharex=ax_err)
    sep, clear = _time_series(traj)
    if sep is not None:
        ax_dist.plot(t, sep, "c-", lw=1.0, label="min inter-drone distance")
    if clear is not None:
        ax_dist.plot(t, clear, "0.3", lw=1.0, label="min obstacle clearance")
        ax_dist.axhline(0.0, color="r", lw=0.8, ls=":")
    if sep is None and clear is None:
        ax_dist.text(
            0.5,
            0.5,
            "one drone, no obstacles",
            ha="center",
            va="center",
            transform=ax_dist.transAxes,
        )
    ax_dist.set(xlabel="time (s)", ylabel="distance (m)")
    _mark_settle([ax_err, ax_ratio, ax_dist], metrics.get("settle_time"))
    fig.savefig(out_path, dpi=DPI, format="png")
