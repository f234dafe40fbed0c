"""One summary figure of a run (PNG), drawn with matplotlib's Agg canvas (no pyplot, no display).

All positions are in the mission frame (local ENU: x east, y north, z up), metres; times in s.

(a) Top view (x, y), equal aspect: target ground-truth path with start/end markers, formation
    centre path, every drone's path and final position (a leader drawn black, star marker),
    obstacle rectangles (grey) with their avoidance ellipses including the margin (dashed), and
    the desired orbit circle of radius r_d around the target's final position (dotted).
(b) 3-D view, equal aspect, of the final part of the run (the last 20 %, shortened to the tail
    in which the centre stays within 1.5 max(r_a, r_d) of its final position): drone paths, the
    final formation (edges between sphere members) and the sphere of radius r_a around the
    final centre (wireframe).
(b') Side view: altitude z against the along-track distance (projection on the target's net
    direction of travel, or x east when the target moves less than 1 m), obstacle boxes grey.
(c) Errors against time, log scale: orbit-radius error |r_t - r_d| and the largest
    sphere-radius error over the members.
(d) Thomson energy ratio as E/E_min - 1 (log scale, clipped at 1e-6); below it the minimum
    inter-drone distance and, with obstacles, the minimum drone-to-box clearance (< 0: inside).
The settle time (a flown run's end-to-end one), when there is one, is a vertical line in
(c) and (d). What a flight's log lacks (NaN: the target, the formation centre, a vehicle's
states) is left out of every panel, and a panel with nothing to show says n/a.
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
from vehicle_link.laws.avoidance import Obstacles, box_clearance, obstacle_ellipse

SIZE_IN = (16.0, 10.0)
DPI = 120
LOG_FLOOR = 1e-6
TAIL = 0.2
GREY: dict[str, Any] = {"fc": "0.65", "ec": "0.3"}


def _fmt(value: Any, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def _settle(m: Mapping[str, Any]) -> tuple[float | None, str]:
    """The settle time to mark and its label: a flown run's end-to-end one (around the
    estimate, gcs.flight) where it has one, else the headless one."""
    key = "settle_time_end_to_end"
    if key in m and key not in m.get("unavailable", {}):
        return m[key], "settled end to end"
    return m.get("settle_time"), "settled"


def _part_text(m: Mapping[str, Any], settle_key: str, start_key: str) -> str:
    """Which part of the run the orbit numbers cover: the settled part, or the unsettled
    run's last part (gcs.metrics.SETTLED_PART), or why the settle time is unknown."""
    settle, start = m.get(settle_key), m.get(start_key)
    if settle is not None:
        return f"settled at {settle:.1f} s, taken from then"
    if settle_key in m.get("unavailable", {}):
        return "settle time unknown"
    if start is None or "duration" not in m:
        return "not settled"
    return f"not settled, taken over the last {m['duration'] - start:.1f} s"


def _title(traj: Trajectory, m: Mapping[str, Any]) -> str:
    """The figure's headline: the formation's final numbers, the orbit error around the
    target its metrics were taken around, and a flown run's around the estimate it steered
    by (end-to-end bands), each with the part of the run it covers."""
    around = "estimated" if m.get("target_source") == "estimate" else "true"
    lines = [
        f"{traj.scenario}: N = {traj.p.shape[1]}, "
        f"final E/E_min {_fmt(m.get('thomson_energy_ratio'), '.4f')}, "
        f"min separation {_fmt(m.get('min_separation'), '.2f', ' m')}",
        f"around the {around} target: orbit error mean "
        f"{_fmt(m.get('orbit_radius_error_mean'), '.3f', ' m')}, "
        f"max {_fmt(m.get('orbit_radius_error_max'), '.3f', ' m')} "
        f"({_part_text(m, 'settle_time', 'settled_part_start')})",
    ]
    if "orbit_radius_error_mean_vs_estimate" in m:
        lines.append(
            "around the estimate it steered by (end-to-end bands): orbit error mean "
            f"{_fmt(m.get('orbit_radius_error_mean_vs_estimate'), '.3f', ' m')}, "
            f"max {_fmt(m.get('orbit_radius_error_max_vs_estimate'), '.3f', ' m')} "
            f"({_part_text(m, 'settle_time_end_to_end', 'settled_part_start_end_to_end')})"
        )
    if m.get("degraded"):
        lines.append("DEGRADED RUN: " + "; ".join(m["degraded"]))
    return "\n".join(lines)


def _colours(sphere: Any) -> list[Any]:
    n = len(sphere)
    cmap = colormaps["tab10" if n <= 10 else "turbo"]
    return [cmap(i if n <= 10 else i / (n - 1)) if s else "k" for i, s in enumerate(sphere)]


def _marker(member: bool) -> dict[str, Any]:
    return {"marker": "o", "s": 30} if member else {"marker": "*", "s": 150}


def _known(x: Array) -> bool:
    """Whether a series has any sample that is a number (a flight's log may lack it)."""
    return bool(np.isfinite(x).any())


def _top_view(ax: Axes, traj: Trajectory, colours: list[Any], target: str) -> None:
    ab = obstacle_ellipse(traj.obstacle_half_extents, traj.margin)
    for k, (c, h) in enumerate(zip(traj.obstacle_centres, traj.obstacle_half_extents, strict=True)):
        box = Rectangle((c[0] - h[0], c[1] - h[1]), 2 * h[0], 2 * h[1], **GREY)
        ax.add_patch(box).set_label("obstacle" if k == 0 else None)
        ring = Ellipse((c[0], c[1]), 2 * ab[k, 0], 2 * ab[k, 1], fill=False, ls="--", ec="0.3")
        ax.add_patch(ring).set_label("avoidance ellipse (+ margin)" if k == 0 else None)
    pt, n = traj.p_t, traj.p.shape[1]
    if _known(pt):
        ring = Circle((pt[-1, 0], pt[-1, 1]), traj.r_d, fill=False, ls=":", ec="r", lw=1.8)
        ax.add_patch(ring).set(label=f"desired orbit, r_d = {traj.r_d:g} m", zorder=4)
        ax.plot(pt[:, 0], pt[:, 1], "r-", lw=1.5, label=f"target ({target})")
        ax.plot(*pt[0, :2], "ro", ms=10, mfc="none", label="target start")
        ax.plot(*pt[-1, :2], "rs", ms=6, label="target end")
    if _known(traj.p_c):
        ax.plot(*traj.p_c[:, :2].T, "--", color="0.2", lw=0.9, label="formation centre")
    for i, member in enumerate(traj.sphere):
        name = f"drone {i}" if n <= 8 else ("drones" if i == 0 else None)
        xy = traj.p[:, i, :2]
        if not _known(xy):
            continue
        ax.plot(xy[:, 0], xy[:, 1], color=colours[i], lw=0.8, label=name if member else "leader")
        ax.scatter(*xy[-1], color=colours[i], ec="w", lw=0.5, zorder=3, **_marker(member))
    ax.set(xlabel="x east (m)", ylabel="y north (m)", title="(a) top view")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, framealpha=0.85)


def _tail_start(traj: Trajectory) -> int:
    far = np.linalg.norm(traj.p_c - traj.p_c[-1], axis=1) > 1.5 * max(traj.r_a, traj.r_d)
    last_far = int(np.nonzero(far)[0][-1]) + 1 if far.any() else 0
    return min(max(int(len(traj.t) * (1 - TAIL)), last_far), len(traj.t) - 2)


def _view_3d(ax: Any, traj: Trajectory, colours: list[Any]) -> None:
    s = _tail_start(traj)
    p, centre, r = traj.p[s:], traj.p_c[-1], traj.r_a
    for i, member in enumerate(traj.sphere):
        ax.plot(*p[:, i].T, color=colours[i], lw=0.8)
        ax.scatter(*p[-1, i], color=colours[i], depthshade=False, **_marker(member))
    members = p[-1, traj.sphere]
    for a, b in combinations(members if len(members) <= 12 else [], 2):
        ax.plot(*np.stack([a, b]).T, color="0.3", lw=0.7)
    pts = p.reshape(-1, 3)
    if _known(centre):
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
        unit = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])
        ball = centre[:, None, None] + r * unit
        ax.plot_wireframe(*ball, color="0.55", lw=0.4, alpha=0.6)
        ax.scatter(*centre, color="k", marker="+", s=60)
        pts = np.concatenate([pts, ball.reshape(3, -1).T])
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    pad = 0.05 * float(np.max(hi - lo)) + 1e-3
    ax.set(xlim=(lo[0] - pad, hi[0] + pad), ylim=(lo[1] - pad, hi[1] + pad))
    ax.set_zlim(lo[2] - pad, hi[2] + pad)
    ax.set_box_aspect(tuple(hi - lo + 2 * pad), zoom=0.85)
    ax.set(xlabel="x east (m)", ylabel="y north (m)")
    ax.set_zlabel("z up (m)", labelpad=-1)
    ax.tick_params(labelsize=7, pad=0)
    ax.locator_params(nbins=5)
    ax.set_title(f"(b) final {traj.t[-1] - traj.t[s]:.1f} s; sphere r_a = {r:g} m", fontsize=10)


def _side_view(ax: Axes, traj: Trajectory, colours: list[Any]) -> None:
    d = traj.p_t[-1, :2] - traj.p_t[0, :2]
    along = float(np.hypot(*d)) > 1.0
    u = d / np.hypot(*d) if along else np.array([1.0, 0.0])
    for c, h in zip(traj.obstacle_centres, traj.obstacle_half_extents, strict=True):
        w = abs(h[0] * u[0]) + abs(h[1] * u[1])
        ax.add_patch(Rectangle((c[:2] @ u - w, c[2] - h[2]), 2 * w, 2 * h[2], **GREY))
    ax.plot(traj.p_c[:, :2] @ u, traj.p_c[:, 2], "k--", lw=1.0)
    for i in range(traj.p.shape[1]):
        ax.plot(traj.p[:, i, :2] @ u, traj.p[:, i, 2], color=colours[i], lw=0.8)
    bearing = np.degrees(np.arctan2(u[0], u[1])) % 360
    xlabel = f"along-track distance (m), bearing {bearing:.0f}°" if along else "x east (m)"
    ax.set(xlabel=xlabel, ylabel="z up (m)", title="(b') side view")
    ax.grid(alpha=0.3)


def _distances(traj: Trajectory) -> tuple[Array | None, Array | None]:
    """Minimum inter-drone distance (T,) and minimum obstacle clearance (T,), None if n/a
    (or unknown throughout: a vehicle without states)."""
    t_len, n = traj.p.shape[:2]
    sep = clear = None
    if n >= 2:
        i, j = np.triu_indices(n, k=1)
        sep = np.min(np.linalg.norm(traj.p[:, i] - traj.p[:, j], axis=-1), axis=1)
    if traj.obstacle_centres.shape[0] > 0:
        obs = Obstacles(traj.obstacle_centres, traj.obstacle_half_extents)
        clear = box_clearance(traj.p.reshape(-1, 3), obs).reshape(t_len, -1).min(axis=1)
    known = [x if x is not None and _known(x) else None for x in (sep, clear)]
    return known[0], known[1]


def _finish(axes: list[Axes], settle: float | None, what: str) -> None:
    for k, ax in enumerate(axes):
        if settle is not None:
            label = f"{what}, {settle:.1f} s" if k == 0 else None
            ax.axvline(settle, color="g", ls="-.", lw=1.0, label=label)
        ax.grid(alpha=0.3, which="both" if ax.get_yscale() == "log" else "major")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)
        else:
            ax.text(0.5, 0.5, "n/a", ha="center", va="center", transform=ax.transAxes)


def render_run_figure(traj: Trajectory, metrics: Mapping[str, Any], out_path: Path) -> None:
    """Write the run's summary figure (panels as in the module docstring) as a PNG."""
    fig = Figure(figsize=SIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    fig.suptitle(_title(traj, metrics), fontsize=12)
    grid = fig.add_gridspec(2, 3, width_ratios=(1.3, 1.05, 1.0))
    colours = _colours(traj.sphere)
    target = "estimate" if metrics.get("target_source") == "estimate" else "ground truth"
    _top_view(fig.add_subplot(grid[:, 0]), traj, colours, target)
    _view_3d(fig.add_subplot(grid[0, 1], projection="3d"), traj, colours)
    _side_view(fig.add_subplot(grid[1, 1]), traj, colours)

    t, traces = traj.t, error_traces(traj)
    ax_err = fig.add_subplot(grid[0, 2])
    ax_err.set_yscale("log")
    if _known(traces.orbit):
        ax_err.plot(t, np.maximum(traces.orbit, LOG_FLOOR), "k-", lw=1, label="orbit |r_t - r_d|")
    if traces.sphere.shape[1] > 0 and _known(traces.sphere):
        worst = np.maximum(traces.sphere.max(axis=1), LOG_FLOOR)
        ax_err.plot(t, worst, "b-", lw=1, label="sphere, max over members")
    ax_err.set(xlabel="time (s)", ylabel="error (m)", title="(c) orbit and sphere radius errors")

    sep, clear = _distances(traj)
    lower = grid[1, 2].subgridspec(2 if clear is None else 3, 1)
    ax_ratio = fig.add_subplot(lower[0], sharex=ax_err)
    ax_ratio.set_yscale("log")
    if traces.ratio is not None and _known(traces.ratio):
        ax_ratio.plot(t, np.maximum(traces.ratio - 1, LOG_FLOOR), "m-", lw=1, label="E/E_min - 1")
    ax_ratio.set(ylabel="E/E_min - 1", title="(d) Thomson energy ratio, distances")

    ax_dist = fig.add_subplot(lower[1], sharex=ax_err)
    if sep is not None:
        ax_dist.plot(t, sep, "c-", lw=1, label="min inter-drone distance")
    ax_dist.set(ylabel="distance (m)")
    axes = [ax_err, ax_ratio, ax_dist]
    if clear is not None:
        axes.append(ax_clear := fig.add_subplot(lower[2], sharex=ax_err))
        ax_clear.plot(
            t, clear, "-", color="0.3", lw=1, label="min obstacle clearance (< 0: inside)"
        )
        ax_clear.axhline(0.0, color="r", lw=0.8, ls=":")
        ax_clear.set(ylabel="clearance (m)")
    axes[-1].set_xlabel("time (s)")
    _finish(axes, *_settle(metrics))
    fig.savefig(out_path, dpi=DPI, format="png")
