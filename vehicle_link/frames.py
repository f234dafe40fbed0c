"""Frame conversions: mission ENU <-> MAVLink NED, ENU <-> geodetic (WGS-84, closed forms
both ways; tests/unit/test_frames.py holds them to pymap3d's).

The mission frame is local ENU (m) anchored at the scenario origin; MAVLink local frames are
NED relative to each vehicle's own EKF origin (its home); geodetic is WGS-84 (deg, m AMSL).

Altitudes AMSL (MAVLink's, the scenario origin's) are converted as heights above the
ellipsoid: the geoid's undulation there (tens of metres) is common to a point and the
origin, so it cancels from their ENU difference to within its slope (a few centimetres a
kilometre); an absolute ECEF position would be off by it.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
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


#: WGS-84: semi-major axis a (m), flattening f, and what the conversions derive from them.
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
_B = WGS84_A * (1.0 - WGS84_F)  # semi-minor axis (m)
_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
_EP2 = _E2 / (1.0 - _E2)  # second eccentricity squared


@lru_cache(maxsize=64)
def _origin_frame(origin: Origin) -> tuple[Array, Array]:
    """The origin's ECEF position (3,) and the rotation (3, 3) whose columns are its east,
    north and up unit vectors in ECEF."""
    sp, cp, sl, cl = _origin_trig(origin)
    rotation = np.array([[-sl, -sp * cl, cp * cl], [cl, -sp * sl, cp * sl], [0.0, cp, sp]])
    return np.array(_origin_ecef(origin)), rotation


def enu_to_geodetic(enu: Array, origin: Origin) -> tuple[Array, Array, Array]:
    """(N, 3) ENU positions (m) -> latitude, longitude (deg), altitude (m AMSL), each (N,).

    ECEF x = x_0 + R·enu, then Bowring's method: the reduced latitude β from the point,
    φ = atan2(z + e'²·b·sin³β, p - e²·a·cos³β), twice (machine precision within thousands
    of km of the surface; pymap3d's iterative solution took 0.3 ms for one point, which
    the emulator's hundred cameras asked 500 times a second), and h from φ."""
    x0, rotation = _origin_frame(origin)
    ecef = np.asarray(enu, dtype=float) @ rotation.T + x0
    x, y, z = ecef[:, 0], ecef[:, 1], ecef[:, 2]
    p = np.hypot(x, y)
    beta = np.arctan2(WGS84_A * z, _B * p)
    for _ in range(2):
        lat = np.arctan2(z + _EP2 * _B * np.sin(beta) ** 3, p - _E2 * WGS84_A * np.cos(beta) ** 3)
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
    sin_lat = np.sin(lat)
    n = WGS84_A / np.sqrt(1.0 - _E2 * sin_lat**2)  # the prime vertical's radius of curvature
    alt = p * np.cos(lat) + (z + _E2 * n * sin_lat) * sin_lat - n
    return np.degrees(lat), np.degrees(np.arctan2(y, x)), alt


def _ecef(lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    """One geodetic point (deg, deg, m above the ellipsoid) -> ECEF (m), with N(φ) the
    prime vertical's radius: x = (N + h)·cos φ·cos λ, y = (N + h)·cos φ·sin λ,
    z = (N·(1 - e²) + h)·sin φ."""
    phi, lam = math.radians(lat), math.radians(lon)
    sp, cp = math.sin(phi), math.cos(phi)
    n = WGS84_A / math.sqrt(1.0 - _E2 * sp * sp)
    return (
        (n + alt) * cp * math.cos(lam),
        (n + alt) * cp * math.sin(lam),
        (n * (1.0 - _E2) + alt) * sp,
    )


@lru_cache(maxsize=64)
def _origin_ecef(origin: Origin) -> tuple[float, float, float]:
    """The origin's ECEF position (m), computed once per origin: every fix is converted
    against the same few origins."""
    return _ecef(origin.lat, origin.lon, origin.alt)


@lru_cache(maxsize=64)
def _origin_trig(origin: Origin) -> tuple[float, float, float, float]:
    """sin φ₀, cos φ₀, sin λ₀, cos λ₀ of the origin, once per origin."""
    phi, lam = math.radians(origin.lat), math.radians(origin.lon)
    return math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)


def geodetic_to_enu(lat: float, lon: float, alt: float, origin: Origin) -> Array:
    """One geodetic point (deg, deg, m AMSL) -> (3,) ENU position (m): the ECEF difference
    from the origin, rotated onto the origin's east, north and up (in floats: one call per
    GLOBAL_POSITION_INT: 1.4 µs, against 6.0 µs through pymap3d, on one machine)."""
    x, y, z = _ecef(lat, lon, alt)
    x0, y0, z0 = _origin_ecef(origin)
    dx, dy, dz = x - x0, y - y0, z - z0
    sp, cp, sl, cl = _origin_trig(origin)
    t = cl * dx + sl * dy
    return np.array([cl * dy - sl * dx, cp * dz - sp * t, cp * t + sp * dz])
