"""The safety envelope, always applied last to velocity setpoints (SPEC §3).

Velocities are ENU m/s, positions mission-frame metres. Position limits (altitude band,
geofence) are enforced on the position predicted `horizon` seconds ahead: the velocity
component that would carry the drone out is removed, and a drone already outside is sent
back in. Stages run in a fixed priority order; each stage that changes a setpoint sets its
flag in `EnvelopeResult.clipped`:

    non-finite -> hold (zero)  >  separation  >  geofence  >  altitude  >  speed limits

The speed stage only scales or clips towards zero, so it never undoes the position limits.
Separation (no closing speed towards a neighbour nearer than `min_separation`) is enforced
as far as the later, harder limits allow.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from vehicle_link.laws.checks import require_finite, require_nonnegative, require_positive

#: Speed (m/s) at which a drone found outside a polygon geofence is sent back in.
FENCE_RETURN_SPEED = 1.0

Array = NDArray[np.float64]


class Clip(IntEnum):
    """Column index of each envelope stage in `EnvelopeResult.clipped`."""

    NONFINITE = 0
    SEPARATION = 1
    GEOFENCE = 2
    ALTITUDE = 3
    SPEED_H = 4
    SPEED_V = 5


@dataclass(frozen=True)
class Envelope:
    """Limits: speeds in m/s, altitudes (ENU z) and distances in m, horizon in s,
    max_accel (m/s^2) bounds the acceleration feed-forward sent with a setpoint.

    fence_radius/fence_centre: optional cylinder geofence; fence_polygon: optional convex
    polygon (M, 2) of (x, y) vertices in either winding order.
    """

    max_speed_h: float
    max_speed_v: float
    altitude_floor: float
    altitude_ceiling: float
    min_separation: float = 0.0
    horizon: float = 1.0
    max_accel: float = 3.0
    fence_radius: float | None = None
    fence_centre: tuple[float, float] = (0.0, 0.0)
    fence_polygon: Array | None = None
    _edges: tuple[Array, Array] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        require_positive(self, "max_speed_h", "max_speed_v", "horizon", "max_accel")
        require_nonnegative(self, "min_separation")
        require_finite(self, "altitude_floor", "altitude_ceiling")
        if self.altitude_floor >= self.altitude_ceiling:
            raise ValueError(
                f"altitude_floor: {self.altitude_floor} must be below "
                f"altitude_ceiling {self.altitude_ceiling}"
            )
        if self.fence_radius is not None:
            require_positive(self, "fence_radius")
        if self.fence_polygon is not None:
            object.__setattr__(self, "_edges", _polygon_edges(self.fence_polygon))

    def inside_fence(self, xy: Array) -> NDArray[np.bool_]:
        """True where horizontal positions xy (N, 2) are inside every geofence."""
        xy = np.asarray(xy, dtype=float)
        ok = np.ones(xy.shape[0], dtype=bool)
        if self.fence_radius is not None:
            ok &= np.hypot(*(xy - self.fence_centre).T) <= self.fence_radius
        if self._edges is not None:
            normals, offsets = self._edges
            ok &= np.all(xy @ normals.T <= offsets, axis=1)
        return ok


def _polygon_edges(vertices: Array) -> tuple[Array, Array]:
    """Outward unit normals (M, 2) and offsets (M,) of a convex polygon: inside is n·x <= d."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ValueError("fence_polygon: needs at least 3 (x, y) vertices")
    if not np.all(np.isfinite(v)):
        raise ValueError("fence_polygon: vertices must be finite")
    edges = np.roll(v, -1, axis=0) - v
    cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, 0)[:, 0]
    if np.any(np.hypot(edges[:, 0], edges[:, 1]) == 0):
        raise ValueError("fence_polygon: has repeated consecutive vertices")
    if not (np.all(cross > 0) or np.all(cross < 0)):
        raise ValueError("fence_polygon: must be convex with no collinear vertices")
    sign = 1.0 if np.all(cross > 0) else -1.0  # counter-clockwise: outward normal is (dy, -dx)
    normals = sign * np.column_stack([edges[:, 1], -edges[:, 0]])
    normals /= np.hypot(normals[:, 0], normals[:, 1])[:, None]
    return normals, np.einsum("ij,ij->i", normals, v)


@dataclass(frozen=True)
class EnvelopeResult:
    """v: (N, 3) safe velocities; clipped: (N, len(Clip)) flags, one column per stage."""

    v: Array
    clipped: NDArray[np.bool_]


def _changed(before: Array, after: Array) -> NDArray[np.bool_]:
    return np.asarray(np.any(np.abs(after - before) > 1e-12, axis=-1))


def _separate(p: Array, v: Array, min_sep: float) -> Array:
    """Remove the closing component of v towards every neighbour nearer than min_sep."""
    d = p[None, :, :] - p[:, None, :]  # d[n, m] = p_m - p_n
    r = np.linalg.norm(d, axis=-1)
    np.fill_diagonal(r, np.inf)
    close = r < min_sep
    if not np.any(close):
        return v
    v = v.copy()
    for n, m in zip(*np.nonzero(close), strict=True):
        e = d[n, m] / r[n, m] if r[n, m] > 0 else np.array([1.0, 0.0, 0.0]) * (1 if n < m else -1)
        closing = float(v[n] @ e)
        if closing > 0:
            v[n] -= closing * e
    return v


def _fence(env: Envelope, p: Array, v: Array) -> Array:
    """Cap the outward horizontal speed so the predicted position stays inside the fence."""
    v = v.copy()
    xy, T = p[:, :2], env.horizon
    if env.fence_radius is not None:
        rel = xy - env.fence_centre
        r = np.hypot(rel[:, 0], rel[:, 1])
        e = np.where(r[:, None] > 0, rel / np.where(r > 0, r, 1.0)[:, None], 0.0)
        v_r = np.einsum("ij,ij->i", v[:, :2], e)
        cap = (env.fence_radius - r) / T
        v[:, :2] -= (np.maximum(v_r - cap, 0.0))[:, None] * e
    if env._edges is not None:
        normals, offsets = env._edges
        caps = (offsets[None, :] - xy @ normals.T) / T  # (N, M) allowed n·v per edge
        for _ in range(3):  # cyclic projections; the scaling below makes the result exact
            for e_i in range(normals.shape[0]):
                excess = np.maximum(v[:, :2] @ normals[e_i] - caps[:, e_i], 0.0)
                v[:, :2] -= excess[:, None] * normals[e_i]
        inside = np.all(caps >= 0, axis=1)
        along = v[:, :2] @ normals.T
        ratio = np.where(along > caps, caps / np.where(along > 0, along, 1.0), 1.0)
        scale = np.clip(np.min(ratio, axis=1), 0.0, 1.0)
        v[inside, :2] *= scale[inside, None]
        outside = ~inside
        if np.any(outside):
            centroid = np.mean(env.fence_polygon, axis=0)  # type: ignore[arg-type]
            home = centroid - xy[outside]
            dist = np.maximum(np.hypot(home[:, 0], home[:, 1]), 1e-12)
            v[outside, :2] = home / dist[:, None] * min(env.max_speed_h, FENCE_RETURN_SPEED)
    return v


def apply_envelope(p: Array, v: Array, env: Envelope) -> EnvelopeResult:
    """Clip velocity setpoints v (N, 3) of drones at p (N, 3) into the envelope."""
    p = np.asarray(p, dtype=float)
    v = np.array(v, dtype=float)
    clipped = np.zeros((v.shape[0], len(Clip)), dtype=bool)

    bad = ~np.all(np.isfinite(v), axis=1) | ~np.all(np.isfinite(p), axis=1)
    v[bad] = 0.0
    clipped[:, Clip.NONFINITE] = bad
    p = np.where(np.isfinite(p), p, 0.0)

    if env.min_separation > 0 and p.shape[0] > 1:
        after = _separate(p, v, env.min_separation)
        clipped[:, Clip.SEPARATION] = _changed(v, after)
        v = after

    if env.fence_radius is not None or env._edges is not None:
        after = _fence(env, p, v)
        clipped[:, Clip.GEOFENCE] = _changed(v, after)
        v = after

    lo = (env.altitude_floor - p[:, 2]) / env.horizon
    hi = (env.altitude_ceiling - p[:, 2]) / env.horizon
    vz = np.clip(v[:, 2], lo, hi)
    clipped[:, Clip.ALTITUDE] = np.abs(vz - v[:, 2]) > 1e-12
    v[:, 2] = vz

    speed_h = np.hypot(v[:, 0], v[:, 1])
    over = speed_h > env.max_speed_h
    v[over, :2] *= (env.max_speed_h / speed_h[over])[:, None]
    clipped[:, Clip.SPEED_H] = over
    vz = np.clip(v[:, 2], -env.max_speed_v, env.max_speed_v)
    clipped[:, Clip.SPEED_V] = vz != v[:, 2]
    v[:, 2] = vz
    return EnvelopeResult(v=v, clipped=clipped)
