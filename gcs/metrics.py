"""Run metrics (SPEC §5) computed from a recorded trajectory; pure functions.

Definitions (all distances in metres, times in seconds):
* orbit error e_o(t) = | |p_c - p_t|_h - r_d |, horizontal;
* sphere error e_s(t, n) = | |p_n - p_c| - r_a | for the sphere members;
* Thomson ratio ρ(t) = E/E_min(N) of the members' unit vectors around p_c;
* settle time: judged on the errors' running means (at each sample, the mean of the
  samples within SETTLE_WINDOW / 2 of it; fewer at the ends), the earliest sample time
  from which the means of e_o <= orbit_tol, of every e_s <= sphere_tol and of
  ρ <= ratio_tol hold until the end, provided the run stays so for at least SETTLED_PART
  of its span (a run inside the bands only over its last seconds has not settled). The
  "settled part" is the run from then on; its metrics are taken on the raw samples (a
  maximum shows a spike the mean absorbed). An unsettled run reports settle_time = null
  and its settled-part metrics over the last SETTLED_PART; `settled_part_start` says
  where the part began either way;
* min_obstacle_clearance: smallest signed distance of any drone to any box (< 0: inside);
* setpoint_clips: setpoints that any envelope stage changed;
* last_*: the formation over the run's last LAST_WINDOW s (all of it if shorter): sphere
  error mean and 95th percentile over every member and sample, Thomson ratio mean, the
  members' centroid offset |mean_n p_n - p_c| mean (how far the drones trail the commanded
  centre) and the smallest pairwise distance.

A trajectory may lack an input (NaN: a flight without a target position, a formation
centre or some vehicle's states); every metric that needs it is then null, and so are
settle_time and settled (whether the run settled is unknown), the settled part being the
last SETTLED_PART.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.trajectories import Trajectory
from vehicle_link.laws.avoidance import Obstacles, box_signed_distance, in_band, obstacle_radius
from vehicle_link.laws.envelope import Clip
from vehicle_link.laws.formation import thomson_ratio
from vehicle_link.mission.schema import MetricsConfig

Array = NDArray[np.float64]
#: The settled part's least share of the run; also the part an unsettled run is judged on.
SETTLED_PART = 0.2
#: Window (s) of the running means the settle rule judges: a formation holds its errors
#: over seconds, while single samples around a noisy estimate reach 0.1 m and back.
SETTLE_WINDOW = 1.0
#: Slack (s) on the window's edges: a sample exactly SETTLE_WINDOW / 2 away is inside.
EDGE = 1e-6
LAST_WINDOW = 60.0


@dataclass(frozen=True)
class ErrorTraces:
    """Time series behind the metrics: orbit (T,), sphere (T, M), ratio (T,) or None."""

    orbit: Array
    sphere: Array
    ratio: Array | None


def sphere_error(p: Array, p_c: Array, r_a: float) -> Array:
    """| |p_n - p_c| - r_a | (m): how far each drone at p (..., 3) is off the sphere of
    radius r_a (m) around the centre p_c (broadcast against p)."""
    return np.asarray(np.abs(np.linalg.norm(np.asarray(p) - np.asarray(p_c), axis=-1) - r_a))


def error_traces(traj: Trajectory) -> ErrorTraces:
    """The traces of a trajectory; NaN at the samples where an input they need is NaN."""
    rel = traj.p_c[:, :2] - traj.p_t[:, :2]
    orbit = np.abs(np.hypot(rel[:, 0], rel[:, 1]) - traj.r_d)
    members = traj.p[:, traj.sphere, :]
    ratio = thomson_ratio(members, traj.p_c) if members.shape[1] > 0 else None
    if ratio is not None:
        known = np.isfinite(members).all(axis=(1, 2)) & np.isfinite(traj.p_c).all(axis=1)
        ratio = np.where(known, ratio, np.nan)
    sphere = sphere_error(members, traj.p_c[:, None, :], traj.r_a)
    return ErrorTraces(orbit=orbit, sphere=sphere, ratio=ratio)


def traces_known(traces: ErrorTraces) -> bool:
    """Whether every sample of every trace is a number (else the settle time is unknown)."""
    parts = [traces.orbit, traces.sphere, *(() if traces.ratio is None else (traces.ratio,))]
    return all(bool(np.isfinite(x).all()) for x in parts)


def as_number(x: float | np.floating[Any]) -> float | None:
    """x as a float, None if it is not finite (an input was missing)."""
    return float(x) if np.isfinite(x) else None


def running_mean(t: Array, x: Array) -> Array:
    """Running mean of x (T, ...) sampled at t (T,) s: at each sample, the mean of the
    samples within SETTLE_WINDOW / 2 of it (EDGE included; fewer at the run's ends)."""
    half = SETTLE_WINDOW / 2 + EDGE
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.searchsorted(t, t + half, side="right")
    sums = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(x, axis=0)])
    counts = (hi - lo).reshape(-1, *([1] * (x.ndim - 1)))
    return np.asarray((sums[hi] - sums[lo]) / counts, dtype=float)


def smoothed(t: Array, traces: ErrorTraces) -> ErrorTraces:
    """The error traces, sampled at t (T,) s, as their running means."""
    ratio = None if traces.ratio is None else running_mean(t, traces.ratio)
    return ErrorTraces(
        orbit=running_mean(t, traces.orbit), sphere=running_mean(t, traces.sphere), ratio=ratio
    )


def settle_index(t: Array, traces: ErrorTraces, tol: MetricsConfig) -> int | None:
    """Index of the settle time (module docstring) of traces sampled at t (T,) s, None if
    the run did not settle."""
    mean = smoothed(t, traces)
    ok = mean.orbit <= tol.orbit_tol
    if mean.sphere.shape[1] > 0:
        ok &= np.all(mean.sphere <= tol.sphere_tol, axis=1)
    if mean.ratio is not None:
        ok &= mean.ratio <= tol.ratio_tol
    bad = np.nonzero(~ok)[0]
    first = int(bad[-1]) + 1 if bad.size else 0
    if first >= t.size or t[-1] - t[first] < SETTLED_PART * (t[-1] - t[0]):
        return None
    return first


def settled_part(t: Array, idx: int | None) -> slice:
    """The samples of the settled part: from idx, else (unsettled) the last SETTLED_PART."""
    if idx is not None:
        return slice(idx, None)
    start = int(np.searchsorted(t, t[-1] - SETTLED_PART * (t[-1] - t[0])))
    return slice(min(start, t.size - 1), None)


def pairwise_min_distance(p: Array) -> float | None:
    """Smallest distance between any two drones over the run; p: (T, N, 3)."""
    n = p.shape[1]
    if n < 2:
        return None
    i, j = np.triu_indices(n, k=1)
    return as_number(np.min(np.linalg.norm(p[:, i] - p[:, j], axis=-1)))


def _obstacle_metrics(traj: Trajectory) -> dict[str, float | None]:
    flat = traj.p.reshape(-1, 3)
    if traj.obstacle_centres.shape[0] == 0 or not np.isfinite(flat).all():
        return {"min_obstacle_clearance": None, "min_ellipse_radius": None}
    obstacles = Obstacles(traj.obstacle_centres, traj.obstacle_half_extents)
    clearance = float(np.min(box_signed_distance(flat, obstacles)))
    band = in_band(flat, obstacles, traj.margin)
    radius = np.where(band, obstacle_radius(flat, obstacles, traj.margin), np.inf)
    return {"min_obstacle_clearance": clearance, "min_ellipse_radius": float(np.min(radius))}


def last_window_metrics(traj: Trajectory, traces: ErrorTraces) -> dict[str, float | None]:
    """The last_* metrics (module docstring); None where an input is missing."""
    last = traj.t >= traj.t[-1] - LAST_WINDOW
    sphere = traces.sphere[last]
    members = traj.p[last][:, traj.sphere]
    known = sphere.size > 0 and bool(np.isfinite(sphere).all())
    ratio = None if traces.ratio is None else traces.ratio[last]
    offset = np.linalg.norm(members.mean(axis=1) - traj.p_c[last], axis=-1) if known else None
    return {
        "last_window": float(traj.t[-1] - traj.t[last][0]),
        "last_sphere_radius_error_mean": as_number(np.mean(sphere)) if known else None,
        "last_sphere_radius_error_p95": as_number(np.percentile(sphere, 95)) if known else None,
        "last_thomson_energy_ratio_mean": None if ratio is None else as_number(np.mean(ratio)),
        "last_centroid_offset_mean": None if offset is None else as_number(np.mean(offset)),
        "last_min_separation": pairwise_min_distance(traj.p[last]),
    }


def compute_metrics(traj: Trajectory, tol: MetricsConfig) -> dict[str, Any]:
    """The metrics.json contract (issue #2) plus supporting values."""
    traces = error_traces(traj)
    known = traces_known(traces)
    idx = settle_index(traj.t, traces, tol) if known else None
    sl = settled_part(traj.t, idx)
    per_drone = [as_number(x) for x in np.max(traces.sphere[sl], axis=0)]
    measured = [x for x in per_drone if x is not None]
    sphere_max = max(measured) if measured and len(measured) == len(per_drone) else None
    clips = traj.clips
    by_stage = {c.name.lower(): int(np.count_nonzero(clips & (1 << c.value))) for c in Clip}
    ratio = traces.ratio
    metrics: dict[str, Any] = {
        "scenario": traj.scenario,
        "n_vehicles": int(traj.p.shape[1]),
        "orbit_radius_error_mean": as_number(np.mean(traces.orbit[sl])),
        "orbit_radius_error_max": as_number(np.max(traces.orbit[sl])),
        "sphere_radius_error_max": sphere_max,
        "sphere_radius_error_max_per_drone": per_drone,
        "thomson_energy_ratio": None if ratio is None else as_number(ratio[-1]),
        "thomson_energy_ratio_max_settled": None if ratio is None else as_number(np.max(ratio[sl])),
        "min_separation": pairwise_min_distance(traj.p),
        "setpoint_clips": int(np.count_nonzero(clips)),
        "setpoint_clips_by_stage": by_stage,
        "settle_time": float(traj.t[idx]) if idx is not None else None,
        "settled": idx is not None if known else None,
        "settled_part_start": float(traj.t[sl][0]),
        "duration": float(traj.t[-1]),
    }
    metrics.update(_obstacle_metrics(traj))
    metrics.update(last_window_metrics(traj, traces))
    return metrics
