"""Obstacle avoidance with elliptic fields and tangent vectors (SPEC §3).

An obstacle is an axis-aligned box (mission frame, metres) centred at (x_o, y_o, z_o) with
half-extents (l1, l2, l3). Horizontally it is replaced by the smallest-area ellipse holding its
rectangle, semi-axes a = √2 l1 + margin, b = √2 l2 + margin; vertically it acts on drones in
the band |z - z_o| <= l3 + margin. This module is the one home of that geometry (`in_band`,
`obstacle_radius`, `box_signed_distance`) for the law, the emulator, the metrics and the
preflight checks.

Turn convention: with ρ_n the bearing of the drone seen from the obstacle centre and χ_n the
heading of its desired velocity taken on the branch [ρ_n - π, ρ_n + π), the drone turns
counter-clockwise (turn = +1) when ρ_n <= χ_n, clockwise (turn = -1) otherwise. Equivalently,
turn = +1 when the desired velocity has a non-negative angular momentum about the centre,
P × v >= 0. The same rule names the tangent point: turn = +1 takes t = φ + arccos(1/R).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vehicle_link.laws.checks import require_nonnegative, require_positive

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
TurnState = NDArray[np.int8]

_SQRT2 = float(np.sqrt(2.0))
#: Below this distance (m) to the tangent point, the ellipse tangent itself is followed.
_TANGENT_EPS = 1e-9


@dataclass(frozen=True)
class Obstacles:
    """A set of K obstacle boxes: centres (K, 3) and half_extents (K, 3), metres, ENU."""

    centres: Array
    half_extents: Array

    def __post_init__(self) -> None:
        c = np.asarray(self.centres, dtype=float).reshape(-1, 3)
        h = np.asarray(self.half_extents, dtype=float).reshape(-1, 3)
        if c.shape != h.shape:
            raise ValueError("half_extents: must have one row per centre")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(h))):
            raise ValueError("centres: centres and half-extents must be finite")
        if np.any(h <= 0):
            raise ValueError("half_extents: must be > 0 (a box needs a volume)")
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "half_extents", h)

    @classmethod
    def none(cls) -> Obstacles:
        return cls(np.zeros((0, 3)), np.zeros((0, 3)))

    def __len__(self) -> int:
        return int(self.centres.shape[0])


@dataclass(frozen=True)
class AvoidanceParams:
    """margin: added to the ellipse semi-axes and to the band half-height (m);
    lookahead: time to contact (s) along the desired velocity that activates avoidance;
    escape_speed: minimum outward speed (m/s) of a drone found on or inside an ellipse;
    guard: width of the guard band 1 < R < 1 + guard (scaled radius, about guard·a metres)
    in which an active drone's tangent direction is tilted outwards, up to 45° at R = 1, so
    that an autopilot lagging its setpoint does not cut into the ellipse."""

    margin: float = 0.5
    lookahead: float = 4.0
    escape_speed: float = 1.0
    guard: float = 0.1

    def __post_init__(self) -> None:
        require_nonnegative(self, "margin")
        require_positive(self, "lookahead", "escape_speed", "guard")


def obstacle_ellipse(half_extents: Array, margin: float = 0.0) -> Array:
    """Semi-axes (a, b) = (√2 l1 + margin, √2 l2 + margin) of the minimum-area ellipse
    (x - x_o)^2/(2 l1^2) + (y - y_o)^2/(2 l2^2) = 1 holding the box's rectangle.

    half_extents: (K, 3) or (K, 2); returns (K, 2)."""
    h = np.asarray(half_extents, dtype=float)
    return np.asarray(_SQRT2 * h[..., :2] + margin, dtype=float)


def band_half_height(obstacles: Obstacles, margin: float = 0.0) -> Array:
    """Half-height l3 + margin (m) of each of the K obstacles' vertical bands, z_o ± it;
    returns (K,)."""
    return np.asarray(obstacles.half_extents[:, 2] + margin, dtype=float)


def in_band(p: Array, obstacles: Obstacles, margin: float = 0.0) -> BoolArray:
    """Points p (N, 3), metres, ENU, inside each of the K obstacles' vertical bands,
    |z - z_o| <= l3 + margin (`band_half_height`); returns (N, K)."""
    z = np.asarray(p, dtype=float)[:, None, 2]
    band: BoolArray = (
        np.abs(z - obstacles.centres[None, :, 2]) <= (band_half_height(obstacles, margin)[None, :])
    )
    return band


def ellipse_radius(P: Array, ab: Array) -> Array:
    """Scaled radius R = sqrt((P_x/a)^2 + (P_y/b)^2): R < 1 inside, 1 on, > 1 outside.

    P: (..., 2) position relative to the ellipse centre; ab: (..., 2) semi-axes."""
    q = np.asarray(P, dtype=float) / ab
    return np.asarray(np.hypot(q[..., 0], q[..., 1]), dtype=float)


def obstacle_offsets(p: Array, obstacles: Obstacles) -> Array:
    """P = (x - x_o, y - y_o): horizontal offsets (m) of points p (N, 3), ENU, from each of
    the K box centres; returns (N, K, 2)."""
    return np.asarray(np.asarray(p, dtype=float)[:, None, :2] - obstacles.centres[None, :, :2])


def obstacle_radius(p: Array, obstacles: Obstacles, margin: float = 0.0) -> Array:
    """Scaled radius R (`ellipse_radius`) of points p (N, 3), metres, ENU, in the horizontal
    ellipse of each of the K boxes grown by margin (`obstacle_ellipse`); returns (N, K)."""
    ab = obstacle_ellipse(obstacles.half_extents, margin)[None]
    return ellipse_radius(obstacle_offsets(p, obstacles), ab)


def tangent_points(P: Array, ab: Array) -> tuple[Array, Array]:
    """Tangent points (a cos t, b sin t), t = φ ± arccos(1/R), φ = atan2(P_y/b, P_x/a).

    P: (..., 2) outside point relative to the ellipse centre; ab: (..., 2) semi-axes.
    Returns (T_ccw, T_cw), each (..., 2), relative to the centre; T_ccw takes +arccos.
    Degenerate input: for R <= 1 (on or inside) both are the boundary point at t = φ.
    """
    ab, phi, alpha = _tangent_angles(P, ab)
    return _ellipse_point(ab, phi + alpha), _ellipse_point(ab, phi - alpha)


def _tangent_angles(P: Array, ab: Array) -> tuple[Array, Array, Array]:
    """The semi-axes broadcast to P (..., 2), and the angles φ = atan2(P_y/b, P_x/a) and
    arccos(1/R) (0 for R <= 1) of `tangent_points`."""
    P = np.asarray(P, dtype=float)
    ab = np.broadcast_to(np.asarray(ab, dtype=float), P.shape)
    q = P / ab
    R = np.hypot(q[..., 0], q[..., 1])
    return ab, np.arctan2(q[..., 1], q[..., 0]), np.arccos(1.0 / np.maximum(R, 1.0))


def _ellipse_point(ab: Array, t: Array) -> Array:
    """(a cos t, b sin t): the ellipse's point at parameter t, (..., 2)."""
    return np.stack([ab[..., 0] * np.cos(t), ab[..., 1] * np.sin(t)], axis=-1)


def turn_direction(P: Array, v: Array) -> NDArray[np.int8]:
    """Turn sense around the obstacle: +1 counter-clockwise when P × v >= 0, else -1.

    P: (..., 2) drone position relative to the obstacle centre; v: (..., 2) desired velocity.
    """
    cross = P[..., 0] * v[..., 1] - P[..., 1] * v[..., 0]
    return np.where(cross >= 0.0, 1, -1).astype(np.int8)


def time_to_contact(P: Array, v: Array, ab: Array) -> Array:
    """Time (s) until the ray P + τ v first meets the ellipse; inf if it never does.

    P, v, ab: (..., 2). Points on or inside the ellipse return 0."""
    q = P / ab
    w = v / ab
    ww = (w * w).sum(axis=-1)
    qw = (q * w).sum(axis=-1)
    c = (q * q).sum(axis=-1) - 1.0
    disc = qw**2 - ww * c
    approaching = (qw < 0.0) & (disc >= 0.0) & (ww > 0.0)
    tau = (-qw - np.sqrt(np.maximum(disc, 0.0))) / np.where(ww > 0.0, ww, 1.0)
    tau = np.where(approaching, np.maximum(tau, 0.0), np.inf)
    return np.asarray(np.where(c <= 0.0, 0.0, tau), dtype=float)


def tangent_direction(P: Array, ab: Array, turn: NDArray[np.int8]) -> Array:
    """Unit direction χ_n from the drone at P (..., 2) to its chosen tangent point.

    Where the drone is on the ellipse (the tangent point coincides with it), the ellipse's
    own tangent (−a sin φ, b cos φ)·turn is returned."""
    ab, phi, alpha = _tangent_angles(P, ab)
    d = _ellipse_point(ab, phi + np.where(turn > 0, alpha, -alpha)) - P  # to T_ccw or T_cw
    norm = np.hypot(d[..., 0], d[..., 1])
    tangent = np.stack([-ab[..., 0] * np.sin(phi), ab[..., 1] * np.cos(phi)], -1)
    along = turn[..., None] * tangent / np.hypot(tangent[..., 0], tangent[..., 1])[..., None]
    safe = np.where(norm > _TANGENT_EPS, norm, 1.0)[..., None]
    return np.asarray(np.where((norm > _TANGENT_EPS)[..., None], d / safe, along), dtype=float)


def _out_of_reach(R: Array, ab: Array, v: Array, lookahead: float) -> BoolArray:
    """(N, K): where a drone at scaled radius R (N, K) of each ellipse of semi-axes
    ab (1, K, 2) m is farther from it, at least (R - 1)·min(a, b) m, than its horizontal
    velocity v (N, 3) m/s carries it within lookahead s (with a margin): it cannot be
    active for that obstacle."""
    reach = np.hypot(v[:, 0], v[:, 1]) * (lookahead * (1.0 + 1e-6))
    return np.asarray((R - 1.0) * ab.min(axis=-1) > reach[:, None] + 1e-9)


def avoidance_velocity(
    p: Array,
    v_des: Array,
    obstacles: Obstacles,
    params: AvoidanceParams,
    turn_prev: TurnState,
) -> tuple[Array, TurnState]:
    """Tangent-vector avoidance applied to desired velocities.

    p, v_des: (N, 3) positions (m) and desired velocities (m/s); turn_prev: (N, K) turn
    state from the previous call (0 = inactive). A drone in an obstacle's band is active
    for it when its desired velocity reaches the ellipse within `lookahead` seconds, and
    stays active (keeping its turn sense) while the desired path still crosses the ellipse.
    An active drone flies at its desired speed towards its tangent point (tilted outwards
    inside the guard band); of several obstacles the one with the earliest contact is
    avoided. A drone on or inside an ellipse leaves along the outward normal at
    max(|v_des|, escape_speed). The vertical component is never changed.
    Returns (v, turn) with v: (N, 3) and turn: (N, K).
    """
    p = np.asarray(p, dtype=float)
    v = np.array(v_des, dtype=float)
    n, k = p.shape[0], len(obstacles)
    if k == 0:
        return v, np.zeros((n, 0), dtype=np.int8)
    ab = obstacle_ellipse(obstacles.half_extents, params.margin)[None, :, :]  # (1, K, 2)
    P = obstacle_offsets(p, obstacles)  # (N, K, 2)
    R = ellipse_radius(P, ab)
    if not turn_prev.any() and _out_of_reach(R, ab, v, params.lookahead).all():
        return v, np.zeros(turn_prev.shape, dtype=np.int8)
    u = v[:, None, :2]  # (N, 1, 2): broadcasts against the K obstacles
    band = in_band(p, obstacles, params.margin)
    tau = time_to_contact(P, u, ab)
    crossing = band & (R > 1.0) & np.isfinite(tau)
    active = crossing & ((tau <= params.lookahead) | (turn_prev != 0))
    inside = band & (R <= 1.0)
    if not (active.any() or inside.any()):
        return v, np.zeros(turn_prev.shape, dtype=np.int8)

    turn = np.where(active, np.where(turn_prev != 0, turn_prev, turn_direction(P, u)), 0)
    turn = np.where(inside, turn_prev, turn).astype(np.int8)

    urgency = np.where(active, tau, np.inf)
    urgency = np.where(inside, -R, urgency)  # the deepest incursion first
    choice = np.argmin(urgency, axis=1)
    rows = np.arange(n)
    chosen_active = active[rows, choice]
    chosen_inside = inside[rows, choice]
    Pc, abc = P[rows, choice], ab[0, choice]
    speed = np.hypot(v[:, 0], v[:, 1])

    tangent = tangent_direction(Pc, abc, np.where(turn[rows, choice] != 0, turn[rows, choice], 1))
    grad = Pc / abc**2  # outward normal of x^2/a^2 + y^2/b^2 = R^2 at Pc
    grad_norm = np.hypot(grad[:, 0], grad[:, 1])
    flat = grad_norm < 1e-300  # at the very centre: leave east
    normal = np.where(flat[:, None], [1.0, 0.0], grad / np.where(flat, 1.0, grad_norm)[:, None])

    tilt = np.minimum(np.maximum((1.0 + params.guard - R[rows, choice]) / params.guard, 0.0), 1.0)
    tilted = tangent + tilt[:, None] * normal
    tilted /= np.hypot(tilted[:, 0], tilted[:, 1])[:, None]
    v[:, :2] = np.where(chosen_active[:, None], tilted * speed[:, None], v[:, :2])
    escape = normal * np.maximum(speed, params.escape_speed)[:, None]
    v[:, :2] = np.where(chosen_inside[:, None], escape, v[:, :2])
    return v, turn


def box_signed_distance(p: Array, obstacles: Obstacles) -> Array:
    """Signed Euclidean distance (m) from points p (N, 3) to each box: (N, K), < 0 inside."""
    p = np.asarray(p, dtype=float)
    if len(obstacles) == 0:
        return np.zeros((p.shape[0], 0))
    q = np.abs(p[:, None, :] - obstacles.centres[None]) - obstacles.half_extents[None]
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return np.asarray(outside + inside, dtype=float)


def box_clearance(p: Array, obstacles: Obstacles) -> Array:
    """Distance (m) from points p (N, 3), ENU, to the nearest box (`box_signed_distance`):
    (N,), < 0 inside, +inf without boxes."""
    return np.asarray(np.min(box_signed_distance(p, obstacles), axis=1, initial=np.inf))
