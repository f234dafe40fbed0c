"""Formation-centre guidance: the Lyapunov vector field around the target (SPEC §3).

Horizontal vectors are (x east, y north) in the mission frame, metres and m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vehicle_link.laws.checks import require_finite, require_positive
from vehicle_link.laws.formation import saturation_scale

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GuidanceGains:
    """Gains of the centre command.

    r_d: standoff (orbit) radius (m); v0: field speed (m/s); k_a: field gain (-), so the
    field speed is k_a v0; max_speed: horizontal saturation of v_c (m/s); altitude: centre
    altitude above the mission origin (m); k_z: altitude-hold gain (1/s); max_climb: vertical
    saturation of v_c (m/s).
    """

    r_d: float
    v0: float
    k_a: float
    max_speed: float
    altitude: float
    k_z: float = 1.0
    max_climb: float = 1.0

    def __post_init__(self) -> None:
        require_positive(self, "r_d", "v0", "k_a", "max_speed", "k_z", "max_climb")
        require_finite(self, "altitude")


def motion_ahead(v_c: Array, a_c: Array, lead: float) -> tuple[Array, Array]:
    """The centre's velocity (m/s) and acceleration (m/s²) `lead` s ahead, on a constant
    turn: horizontally v_c and a_c turned by ω·lead, ω = (v_c × a_c)_z / |v_c,h|² (rad/s;
    the centre orbiting the target turns at |v_c|/r_d), vertically v_z + a_z·lead. The
    feed-forward for a vehicle that answers its setpoints `lead` s late (its response
    delay), which otherwise trails a turning centre by about |v_c|·lead."""
    vx, vy, vz = np.asarray(v_c, dtype=float).tolist()
    ax, ay, az = np.asarray(a_c, dtype=float).tolist()
    speed2 = vx * vx + vy * vy
    omega = (vx * ay - vy * ax) / speed2 if speed2 > 1e-6 else 0.0
    c, s = math.cos(omega * lead), math.sin(omega * lead)
    v_ahead = np.array([c * vx - s * vy, s * vx + c * vy, vz + az * lead])
    return v_ahead, np.array([c * ax - s * ay, s * ax + c * ay, az])


#: The least positive double: max(r_t, _LEAST) is r_t itself for every r_t > 0.
_LEAST = 5e-324


def lyapunov_field(p_c: Array, p_t: Array, r_d: float, v0: float, k_a: float) -> Array:
    """Lyapunov vector field f_c = (f_xc, f_yc) steering the centre onto the orbit r_d.

    With (x, y) = p_c - p_t and r_t = |(x, y)|:
        f_xc = -k_a (v0/r_t) [x (r_t^2 - r_d^2)/(r_t^2 + r_d^2) + y (2 r_t r_d)/(r_t^2 + r_d^2)]
        f_yc = -k_a (v0/r_t) [y (r_t^2 - r_d^2)/(r_t^2 + r_d^2) - x (2 r_t r_d)/(r_t^2 + r_d^2)]
    p_c, p_t: (..., 2) or longer (only x, y are used); returns (..., 2), |f_c| = k_a v0.
    The orbit is counter-clockwise. Degenerate input: at r_t = 0 the direction is undefined;
    the field points east, (k_a v0, 0), which is its limit along +x (radially outward).
    """
    rel = np.asarray(p_c, dtype=float)[..., :2] - np.asarray(p_t, dtype=float)[..., :2]
    return np.stack(_field(rel[..., 0], rel[..., 1], r_d, v0, k_a), axis=-1)


def _field(x: Any, y: Any, r_d: float, v0: float, k_a: float) -> tuple[Any, Any]:
    """(f_xc, f_yc) of `lyapunov_field` at (x, y) = p_c - p_t, m: arrays or numbers alike
    (numbers for the ground station's one centre, `centre_step`), in the same operations."""
    r_t = np.hypot(x, y)
    # (v0/r_t)(x, y) = v0 (u_x, u_y): written with the unit vector u, no term overflows
    # for tiny r_t; at r_t = 0, u = +x (0 / the least positive double, plus 1). A number
    # takes the builtin max (quicker on one value, NaN kept as np.maximum keeps it).
    if isinstance(r_t, float):
        r_t = float(r_t)
        safe = max(r_t, _LEAST)
    else:
        safe = np.maximum(r_t, _LEAST)
    u_x, u_y = x / safe + (r_t == 0.0), y / safe
    r2 = r_t * r_t
    den = r2 + r_d * r_d
    radial = (r2 - r_d * r_d) / den
    circ = (2.0 * r_d) * r_t / den
    gain = -k_a * v0
    return (u_x * radial + u_y * circ) * gain, (u_y * radial - u_x * circ) * gain


def centre_velocity(p_c: Array, p_t: Array, v_t: Array, gains: GuidanceGains) -> Array:
    """Centre command v_c = sat(f_c + v̂_t) horizontally, altitude hold vertically.

    p_c: (3,) or (N, 3) centre; p_t: (2,) or (N, 2) and v_t: (2,) estimated target position
    and velocity; returns v_c with the shape of p_c (m/s, ENU).
    v_cz = clip(k_z (altitude - z_c), ±max_climb).
    """
    p_c = np.asarray(p_c, dtype=float)
    p_t, v_t = np.asarray(p_t, dtype=float), np.asarray(v_t, dtype=float)
    x_t, y_t = p_t[..., 0], p_t[..., 1]
    v_c = _centre_velocity(p_c[..., 0], p_c[..., 1], p_c[..., 2], x_t, y_t, v_t[0], v_t[1], gains)
    return np.stack(v_c, axis=-1)


def _centre_velocity(
    x: Any, y: Any, z: Any, x_t: Any, y_t: Any, v_tx: float, v_ty: float, gains: GuidanceGains
) -> tuple[Any, Any, Any]:
    """(v_cx, v_cy, v_cz) of `centre_velocity`, sat(f_c + v̂_t) and the clipped altitude
    hold, for a centre at (x, y, z) and a target at (x_t, y_t) moving at (v_tx, v_ty), m and
    m/s: arrays or numbers alike."""
    f_x, f_y = _field(x - x_t, y - y_t, gains.r_d, gains.v0, gains.k_a)
    v_x, v_y = f_x + v_tx, f_y + v_ty
    scale = saturation_scale(v_x * v_x + v_y * v_y, gains.max_speed)
    climb, top = gains.k_z * (gains.altitude - z), gains.max_climb
    if isinstance(climb, float):  # a number: the builtins, as for `_field`
        v_z = min(max(climb, -top), top)
    else:
        v_z = np.minimum(np.maximum(climb, -top), top)
    return v_x * scale, v_y * scale, v_z


@dataclass(frozen=True)
class CentreStep:
    """One ground-station guidance step: v_c (3,) m/s, a_c (3,) m/s^2, and p_next (3,) m,
    the virtual centre dt seconds later."""

    v_c: Array
    a_c: Array
    p_next: Array


def centre_step(
    p_c: Array, p_t: Array, v_t: Array, gains: GuidanceGains, dt: float, h: float = 1e-3
) -> CentreStep:
    """Centre command v_c, its acceleration a_c and the virtual centre after dt seconds.

    p_c: (3,) centre; p_t, v_t: (2,) or (3,) target estimate (constant-velocity model).
    * a_c = dv_c/dt along the centre's own motion: the command depends on p_c - p_t only,
      which moves at w = v_c - v̂_t, so a_c is the directional derivative of
      `centre_velocity` along w (central difference, step h seconds). It is sent as
      acceleration feed-forward so that the autopilots' velocity loops do not lag the
      turning centre.
    * p_next integrates a virtual centre with Heun's method (RK2), the target propagated at
      constant velocity; this keeps the discrete loop's orbit-radius error O(dt^2).
    """
    x, y, z = np.asarray(p_c, dtype=float).tolist()
    x_t, y_t = np.asarray(p_t, dtype=float)[:2].tolist()
    v_tx, v_ty = np.asarray(v_t, dtype=float)[:2].tolist()
    v_x, v_y, v_z = _centre_velocity(x, y, z, x_t, y_t, v_tx, v_ty, gains)
    w_x, w_y = v_x - v_tx, v_y - v_ty  # w = v_c - v̂_t, vertically v_cz
    ahead = _centre_velocity(x + h * w_x, y + h * w_y, z + h * v_z, x_t, y_t, v_tx, v_ty, gains)
    behind = _centre_velocity(x - h * w_x, y - h * w_y, z - h * v_z, x_t, y_t, v_tx, v_ty, gains)
    k2 = _centre_velocity(
        x + dt * v_x,
        y + dt * v_y,
        z + dt * v_z,
        x_t + dt * v_tx,
        y_t + dt * v_ty,
        v_tx,
        v_ty,
        gains,
    )
    v_c = (v_x, v_y, v_z)
    return CentreStep(
        v_c=np.array(v_c),
        a_c=np.array([(a - b) / (2.0 * h) for a, b in zip(ahead, behind, strict=True)]),
        p_next=np.array(
            [p + (0.5 * dt) * (v + k) for p, v, k in zip((x, y, z), v_c, k2, strict=True)]
        ),
    )
