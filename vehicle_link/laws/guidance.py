"""Formation-centre guidance: the Lyapunov vector field around the target (SPEC §3).

Horizontal vectors are (x east, y north) in the mission frame, metres and m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vehicle_link.laws.checks import require_finite, require_positive
from vehicle_link.laws.formation import saturate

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
#: (u_y, u_x) * _ROTATE = (u_y, -u_x): the unit vector turned clockwise by 90°.
_ROTATE = np.array([1.0, -1.0])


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
    r_t = np.hypot(rel[..., 0], rel[..., 1])
    # (v0/r_t)(x, y) = v0 (u_x, u_y): written with the unit vector u, no term overflows
    # for tiny r_t; at r_t = 0, u = +x (0 / the least positive double, then set).
    u = rel / np.maximum(r_t, _LEAST)[..., None]
    if not r_t.all():
        u[r_t == 0.0] = (1.0, 0.0)
    r2 = r_t * r_t
    den = r2 + r_d * r_d
    radial = (r2 - r_d * r_d) / den
    circ = ((2.0 * r_d) * r_t / den)[..., None] * _ROTATE
    return np.asarray((u * radial[..., None] + u[..., ::-1] * circ) * (-k_a * v0), dtype=float)


def centre_velocity(p_c: Array, p_t: Array, v_t: Array, gains: GuidanceGains) -> Array:
    """Centre command v_c = sat(f_c + v̂_t) horizontally, altitude hold vertically.

    p_c: (3,) or (N, 3) centre; p_t: (2,) or (N, 2) and v_t: (2,) estimated target position
    and velocity; returns v_c with the shape of p_c (m/s, ENU).
    v_cz = clip(k_z (altitude - z_c), ±max_climb).
    """
    p_c = np.asarray(p_c, dtype=float)
    pc = p_c.reshape(-1, 3)
    v_c = np.empty(pc.shape)
    f = lyapunov_field(pc, p_t, gains.r_d, gains.v0, gains.k_a)
    v_c[:, :2] = saturate(f + np.asarray(v_t, dtype=float)[:2], gains.max_speed)
    climb = gains.k_z * (gains.altitude - pc[:, 2])
    v_c[:, 2] = np.minimum(np.maximum(climb, -gains.max_climb), gains.max_climb)
    return v_c.reshape(p_c.shape)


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
    p_c = np.asarray(p_c, dtype=float)
    p_t = np.asarray(p_t, dtype=float)[:2]
    v_t = np.asarray(v_t, dtype=float)[:2]
    v_c = centre_velocity(p_c, p_t, v_t, gains)
    w = v_c.copy()
    w[:2] -= v_t
    probes = p_c + np.array([[h], [-h], [dt]]) * np.array([w, w, v_c])
    targets = np.array([p_t, p_t, p_t + dt * v_t])
    ahead, behind, k2 = centre_velocity(probes, targets, v_t, gains)
    return CentreStep(
        v_c=v_c, a_c=(ahead - behind) / (2.0 * h), p_next=p_c + (0.5 * dt) * (v_c + k2)
    )
