"""Formation-centre guidance: the Lyapunov vector field around the target (SPEC §3).

Horizontal vectors are (x east, y north) in the mission frame, metres and m/s.
"""

from __future__ import annotations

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
    x, y = rel[..., 0], rel[..., 1]
    r_t = np.hypot(x, y)
    on_target = r_t == 0.0
    r_safe = np.where(on_target, 1.0, r_t)
    den = r_safe**2 + r_d**2
    radial = (r_safe**2 - r_d**2) / den
    circ = 2.0 * r_safe * r_d / den
    gain = -k_a * v0 / r_safe
    f = np.stack([gain * (x * radial + y * circ), gain * (y * radial - x * circ)], axis=-1)
    return np.asarray(np.where(on_target[..., None], [k_a * v0, 0.0], f), dtype=float)


def centre_velocity(p_c: Array, p_t: Array, v_t: Array, gains: GuidanceGains) -> Array:
    """Centre command v_c = sat(f_c + v̂_t) horizontally, altitude hold vertically.

    p_c: (3,) or (N, 3) centre; p_t, v_t: (2,) estimated target position and velocity;
    returns v_c with the shape of p_c (m/s, ENU). v_cz = clip(k_z (altitude - z_c)).
    """
    p_c = np.asarray(p_c, dtype=float)
    flat = p_c.ndim == 1
    pc = np.atleast_2d(p_c)
    f = lyapunov_field(pc, np.asarray(p_t, dtype=float), gains.r_d, gains.v0, gains.k_a)
    horizontal = saturate(f + np.asarray(v_t, dtype=float)[:2], gains.max_speed)
    climb = np.clip(gains.k_z * (gains.altitude - pc[:, 2]), -gains.max_climb, gains.max_climb)
    v_c = np.column_stack([horizontal, climb])
    return v_c[0] if flat else v_c



def centre_acceleration(
    p_c: Array, p_t: Array, v_t: Array, gains: GuidanceGains, h: float = 1e-3
) -> Array:
    """Centre acceleration a_c = dv_c/dt (m/s^2, (3,)) along the centre's own motion.

    For a constant-velocity target the command depends on p_c - p_t only, which moves at
    w = v_c - v̂_t; a_c is the directional derivative of `centre_velocity` along w, taken
    by a central difference of step h seconds. Sent as acceleration feed-forward so that
    the autopilots' velocity loops do not lag the turning centre.
    """
    p_c = np.asarray(p_c, dtype=float)
    v_c = centre_velocity(p_c, p_t, v_t, gains)
    w = v_c - np.array([*np.asarray(v_t, dtype=float)[:2], 0.0])
    ahead = centre_velocity(p_c + h * w, p_t, v_t, gains)
    behind = centre_velocity(p_c - h * w, p_t, v_t, gains)
    return np.asarray((ahead - behind) / (2.0 * h), dtype=float)


def advance_virtual_centre(
    p_c: Array, p_t: Array, v_t: Array, gains: GuidanceGains, dt: float
) -> tuple[Array, Array]:
    """Integrate the virtual centre p_c (3,) over dt seconds with Heun's method (RK2).

    The target (p_t, v_t: (2,) estimate) is propagated at constant velocity over the step.
    Returns (p_c after dt, v_c at the start of the step). RK2 keeps the orbit-radius error
    of the discrete loop O(dt^2) instead of the O(dt) drift of an Euler step.
    """
    p_c = np.asarray(p_c, dtype=float)
    p_t = np.asarray(p_t, dtype=float)[:2]
    v_t = np.asarray(v_t, dtype=float)[:2]
    k1 = centre_velocity(p_c, p_t, v_t, gains)
    k2 = centre_velocity(p_c + dt * k1, p_t + dt * v_t, v_t, gains)
    return p_c + 0.5 * dt * (k1 + k2), k1
