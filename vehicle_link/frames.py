"""Frame conversions: mission ENU <-> MAVLink NED, ENU <-> geodetic (WGS-84, pymap3d).

The mission frame is local ENU (m) anchored at the scenario origin; MAVLink local frames are
NED relative to each vehicle's own EKF origin (its home); geodetic is WGS-84 (deg, m AMSL).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pymap3d
from numpy.typing import NDArray

from vehicle_link.mission.schema import Origin

Array = NDArray[np.float64]


def ned_to_enu(ned: Array) -> Array:
    """(..., 3) NED vector -> ENU vector."""
    if ned.ndim == 1:
        n, e, d = ned.tolist()
        return np.array([e, n, -d])
    return np.stack([ned[..., 1], ned[..., 0], -ned[..., 2]], axis=-1)


def enu_to_ned(enu: Array) -> Array:
    """(..., 3) ENU vector -> NED vector (the same swap, it is an involution)."""
    return ned_to_enu(enu)


def ned_of(enu: Array) -> tuple[float, float, float]:
    """One (3,) ENU vector -> NED components as floats (the fast path for telemetry)."""
    e, n, u = enu.tolist()
    return n, e, -u


def enu_of(north: float, east: float, down: float) -> tuple[float, float, float]:
    """NED components (a MAVLink message's) -> one ENU vector (east, north, up) as floats."""
    return east, north, -down


def body_to_ned(fwd_right_down: Array, heading: float) -> Array:
    """(3,) vector in the body frame (forward, right, down) -> NED, heading rad from north."""
    c, s = math.cos(heading), math.sin(heading)
    f, r, d = fwd_right_down
    return np.array([c * f - s * r, s * f + c * r, d])


def enu_to_geodetic(enu: Array, origin: Origin) -> tuple[Array, Array, Array]:
    """(N, 3) ENU positions (m) -> latitude, longitude (deg), altitude (m AMSL), each (N,)."""
    lat, lon, alt = pymap3d.enu2geodetic(
        enu[:, 0], enu[:, 1], enu[:, 2], origin.lat, origin.lon, origin.alt
    )
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(alt, float)


@lru_cache(maxsize=64)
def _origin_ecef(origin: Origin) -> tuple[float, float, float]:
    """The origin's ECEF position (m), computed once per origin: every fix is converted
    against the same few origins."""
    x, y, z = pymap3d.geodetic2ecef(origin.lat, origin.lon, origin.alt)
    return float(x), float(y), float(z)


def geodetic_to_enu(lat: float, lon: float, alt: float, origin: Origin) -> Array:
    """One geodetic point (deg, deg, m AMSL) -> (3,) ENU position (m)."""
    x0, y0, z0 = _origin_ecef(origin)
    x, y, z = pymap3d.geodetic2ecef(lat, lon, alt)
    e, n, u = pymap3d.uvw2enu(x - x0, y - y0, z - z0, origin.lat, origin.lon)
    return np.array([float(e), float(n), float(u)])
