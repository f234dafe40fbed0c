"""Staging, before the formation starts: every drone waits at its scenario start position
(SPEC §5's initial conditions), so that a networked run starts where a headless one does.

Positions are mission-frame ENU metres, velocities m/s.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vehicle_link.laws.formation import saturate

Array = NDArray[np.float64]

#: Gain (1/s) and speed limit (m/s) of the flight to the start position.
STATION_GAIN = 1.0
STATION_SPEED = 2.0
#: Integral gain (1/s²) of the start-position hold, the speed (m/s) its term is bounded to
#: and the distance (m) within which it integrates: it removes the steady offset a vehicle
#: holds when its autopilot tracks a biased velocity estimate (PX4 SIH's EKF: 0.2-0.35 m/s
#: off the truth for seconds after the climb, the vehicle stalled 0.3-0.5 m off the start).
#: Farther out it keeps what it has learnt: the bias outlasts an excursion (reset there,
#: PX4 SIH vehicles pushed past 0.5 m drifted back with their whole offset).
STATION_INTEGRAL_GAIN = 0.25
STATION_INTEGRAL_SPEED = 0.6
STATION_INTEGRAL_RADIUS = 0.5
#: A drone within its tolerance of the start position counts as staged below this speed
#: (m/s), or below STATION_GAIN times the tolerance where that is more: the hold flies
#: K_p·d at d m from the start, so a drone settling onto it is no faster at the tolerance's
#: edge, and one that is faster is passing through (`staged`).
STAGED_SPEED = 0.2


def station_velocity(p: Array, station: Array, integral: Array | None = None) -> Array:
    """v = sat(K_p (s - p) + K_i I, STATION_SPEED): towards the start positions s (N, 3)
    from p (N, 3), slowing down on arrival; I (N, 3) m·s is `station_integral`'s integral
    of s - p (none: a proportional flight)."""
    p = np.atleast_2d(np.asarray(p, dtype=float))
    v = STATION_GAIN * (np.atleast_2d(np.asarray(station, dtype=float)) - p)
    if integral is not None:
        v = v + STATION_INTEGRAL_GAIN * np.atleast_2d(np.asarray(integral, dtype=float))
    return saturate(v, STATION_SPEED)


def station_integral(integral: Array, p: Array, station: Array, dt: float) -> Array:
    """I + (s - p) dt for the drones within STATION_INTEGRAL_RADIUS m of their start
    positions s (N, 3); the others' I (farther out, or with no finite position) kept as it
    is; K_i I bounded to STATION_INTEGRAL_SPEED m/s (no wind-up). I, p, s: (N, 3) m·s, m,
    m; dt in s."""
    integral = np.atleast_2d(np.asarray(integral, dtype=float))
    offset = np.atleast_2d(np.asarray(station, dtype=float)) - np.atleast_2d(
        np.asarray(p, dtype=float)
    )
    with np.errstate(invalid="ignore"):
        near = np.linalg.norm(offset, axis=1, keepdims=True) <= STATION_INTEGRAL_RADIUS
    summed = np.where(near, integral + np.where(near, offset, 0.0) * dt, integral)
    return saturate(summed, STATION_INTEGRAL_SPEED / STATION_INTEGRAL_GAIN)


def station_reference(station: Array, integral: Array) -> Array:
    """r = s + (K_i / K_p) I: the position (N, 3) m whose autopilot position loop, of gain
    K_p (AUTOPILOT_POSITION_GAIN, equal to STATION_GAIN), flies `station_velocity`'s hold
    K_p (s - p) + K_i I, from the start positions s (N, 3) m and `station_integral`'s I
    (N, 3) m·s."""
    s, integral = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (station, integral))
    reference: Array = s + (STATION_INTEGRAL_GAIN / STATION_GAIN) * integral
    return reference


def within_reach(p: Array, station: Array, reach: float) -> NDArray[np.bool_]:
    """Which drones (N,) at p (N, 3) m are within `reach` m of their start positions s
    (N, 3). A vehicle that takes position setpoints holds its start position there with
    its autopilot's own position loop (`station_reference`, no velocity): that loop runs
    at the autopilot's rate on its own estimate, with no link delay inside it."""
    p, station = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (p, station))
    return np.asarray(np.linalg.norm(p - station, axis=1) <= reach)


def held_motion(t: Array, p: Array) -> tuple[Array, Array]:
    """What a vehicle holds over a window of its states at times t (M,) s and positions
    p (M, 3) m: the mean position, and the velocity of the least-squares line through the
    positions (m/s; zero for one state). The velocity is read off the positions, not the
    autopilot's velocity estimate, which can be biased while the position is not."""
    t = np.asarray(t, dtype=float)
    p = np.atleast_2d(np.asarray(p, dtype=float))
    mean = p.mean(axis=0)
    dt = t - t.mean()
    spread = float(dt @ dt)
    if spread <= 0.0:
        return mean, np.zeros(3)
    return mean, (dt @ (p - mean)) / spread


def staged(p: Array, v: Array, station: Array, tolerance: float) -> NDArray[np.bool_]:
    """Which drones (N,) at p (m) with velocity v (m/s), both (N, 3), are at their start
    positions s (N, 3) m: |p - s| <= `tolerance` m and |v| <= max(STAGED_SPEED, K_p ·
    tolerance), K_p = STATION_GAIN. A tolerance wide enough for a vehicle whose position
    estimate wanders (PX4 SIH: 0.6 m) admits the speed of that wander with it."""
    p, v, station = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (p, v, station))
    near = np.linalg.norm(p - station, axis=1) <= tolerance
    slow = np.linalg.norm(v, axis=1) <= max(STAGED_SPEED, STATION_GAIN * tolerance)
    return np.asarray(near & slow)
