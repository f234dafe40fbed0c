"""Ground-target motion (SPEC §2, §5): pure functions of time, on the terrain plane.

Three kinds, all in the mission frame (ENU m, m/s, s): constant velocity (zero for a
stationary target); a waypoint path flown at constant speed, stopping at the last point or
looping back to the start; and random manoeuvres, a constant velocity plus a seeded random
acceleration held for MANOEUVRE_PERIOD seconds at a time (a piecewise-constant white
acceleration of standard deviation sigma per axis), so that the same seed gives the same
track in the headless simulator and in the emulator.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Seconds each random acceleration of a manoeuvring target is held.
MANOEUVRE_PERIOD = 2.0


def path_state(points: Array, speed: float, t: float, loop: bool) -> tuple[Array, Array]:
    """Position (2,) and velocity (2,) at time t on the polyline points (K, 2) flown at
    `speed` m/s from points[0]; at the end the target stops, or with `loop` flies back to
    points[0] and round again."""
    points = np.asarray(points, dtype=float)
    if loop:
        points = np.vstack([points, points[:1]])
    legs = np.diff(points, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    total = float(lengths.sum())
    if total == 0.0:
        return points[0].copy(), np.zeros(2)
    s = speed * max(t, 0.0)
    if loop:
        s %= total
    elif s >= total:
        return points[-1].copy(), np.zeros(2)
    ends = np.cumsum(lengths)
    k = int(np.searchsorted(ends, s, side="right"))
    k = min(k, len(lengths) - 1)
    start = ends[k] - lengths[k]
    direction = legs[k] / lengths[k] if lengths[k] > 0 else np.zeros(2)
    return points[k] + direction * (s - start), direction * speed


def manoeuvre_offset(sigma: float, seed: int, t: float) -> tuple[Array, Array]:
    """Position (2,) and velocity (2,) added by random manoeuvres up to time t: the
    accelerations a_k ~ N(0, sigma^2 I) of the periods k = 0, 1, … integrated exactly."""
    if sigma <= 0.0 or t <= 0.0:
        return np.zeros(2), np.zeros(2)
    periods = int(t // MANOEUVRE_PERIOD) + 1
    accel = np.random.default_rng(seed).normal(0.0, sigma, size=(periods, 2))
    h = MANOEUVRE_PERIOD
    dt = np.full(periods, h)
    dt[-1] = t - (periods - 1) * h  # the period in progress
    v_end = np.cumsum(accel * dt[:, None], axis=0)
    v_start = v_end - accel * dt[:, None]
    p = np.sum(v_start * dt[:, None] + 0.5 * accel * dt[:, None] ** 2, axis=0)
    return p, v_end[-1]
