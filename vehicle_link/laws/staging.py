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
#: A drone within its tolerance of the start position counts as staged below this speed.
STAGED_SPEED = 0.2


def station_velocity(p: Array, station: Array) -> Array:
    """v = sat(STATION_GAIN (s - p), STATION_SPEED): towards the start positions s (N, 3)
    from p (N, 3), slowing down on arrival."""
    p = np.atleast_2d(np.asarray(p, dtype=float))
    offset = np.atleast_2d(np.asarray(station, dtype=float)) - p
    return saturate(STATION_GAIN * offset, STATION_SPEED)


def staged(p: Array, v: Array, station: Array, tolerance: float) -> NDArray[np.bool_]:
    """Which drones (N,) at p with velocity v (N, 3) are at their start positions (N, 3):
    within `tolerance` m and slower than STAGED_SPEED."""
    p, v, station = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (p, v, station))
    near = np.linalg.norm(p - station, axis=1) <= tolerance
    return np.asarray(near & (np.linalg.norm(v, axis=1) <= STAGED_SPEED))
