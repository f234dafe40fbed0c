"""Point-mass multirotor dynamics shared by the emulator and the headless simulator.

State per vehicle: position p (m), velocity v (m/s) and acceleration a (m/s²), ENU, arrays
(N, 3). The vehicle tracks a velocity setpoint with a first-order response of time constant
τ, or, when the model sets `max_jerk`, with its acceleration moving towards that response's
at most at the jerk limit (an autopilot's input shaping: ArduCopter's); separate horizontal
and vertical acceleration and speed limits; it stays on or above the ground.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from vehicle_link.mission.schema import VehicleModel

Array = NDArray[np.float64]
T = TypeVar("T")


class DelayLine(Generic[T]):
    """A vehicle's response delay in whole control periods: `push(x)` returns what was
    pushed `steps` pushes ago (the first item until there is one that old)."""

    def __init__(self, steps: int) -> None:
        if steps < 0:
            raise ValueError(f"steps: must be >= 0, got {steps}")
        self._items: deque[T] = deque(maxlen=steps + 1)

    def push(self, item: T) -> T:
        self._items.append(item)
        return self._items[0]


def _limit_horizontal(x: Array, limit: float | Array) -> None:
    """Scale rows of x (N, 3) in place so that |(x, y)| <= limit (a number, or one per row)."""
    norm = np.hypot(x[:, 0], x[:, 1])
    over = norm > limit
    if over.any():
        allowed = limit[over] if isinstance(limit, np.ndarray) else limit
        x[over, :2] *= (allowed / norm[over])[:, None]


def _limit(x: Array, horizontal: float | Array, vertical: float | Array) -> None:
    """Limit rows of x (N, 3) in place: |(x, y)| <= horizontal, |z| <= vertical (each a
    number, or one per row)."""
    _limit_horizontal(x, horizontal)
    z = x[:, 2]  # a view: clipped in place
    np.minimum(np.maximum(z, -vertical, out=z), vertical, out=z)


def gust_step(gust: Array, model: VehicleModel, dt: float, rng: np.random.Generator) -> Array:
    """Advance the wind gusts (N, 3), m/s: an Ornstein-Uhlenbeck process per axis with
    standard deviation wind_sigma and correlation time wind_tau, discretised exactly:
    g' = g e^(-dt/τ) + σ sqrt(1 - e^(-2 dt/τ)) ξ, ξ ~ N(0, 1). Zero sigma: zero gusts."""
    if model.wind_sigma == 0.0:
        return np.zeros_like(gust)
    decay = math.exp(-dt / model.wind_tau)
    kick = model.wind_sigma * math.sqrt(1.0 - decay * decay)
    return np.asarray(gust * decay + kick * rng.standard_normal(gust.shape), dtype=float)


def _braking_speed(error: Array, gain: float, jerk: float) -> Array:
    """|a| (N,) that closes a velocity error of norm |e| (N,) without overshoot when the
    acceleration can only fall at `jerk` m/s³: gain·|e| while that can still be unwound
    (|e| <= J / gain²), sqrt(2 J (|e| - J / (2 gain²))) beyond (the two meet there)."""
    knee = jerk / gain**2
    return np.where(
        error <= knee, gain * error, np.sqrt(2.0 * jerk * np.maximum(error - 0.5 * knee, 0.0))
    )


def _clip_change(a: Array, a_des: Array, limit: float) -> Array:
    """a moved towards a_des (N, 3) by at most `limit` per row: horizontal norm, and |z|."""
    change = a_des - a
    _limit(change, limit, limit)
    return np.asarray(a + change)


def step(
    p: Array,
    v: Array,
    a: Array,
    v_cmd: Array,
    model: VehicleModel,
    dt: float,
    ground: float = 0.0,
    a_ff: Array | None = None,
    gust: Array | None = None,
    accel_h: Array | None = None,
    accel_v: Array | None = None,
) -> tuple[Array, Array, Array]:
    """Advance (p, v, a) by dt seconds towards the setpoint v_cmd; returns new (p, v, a).

    The velocity loop is τ v̇ = (v_cmd - v) + τ a_ff, a_ff (N, 3) being an optional
    acceleration feed-forward (m/s^2) as sent with a velocity+acceleration setpoint. Its
    unconstrained response v' = v* + (v - v*) exp(-dt/τ), v* = v_cmd + τ a_ff, is exact;
    the implied acceleration is then limited (horizontal norm <= max_accel_h, |a_z| <=
    max_accel_v). With `max_jerk` J (m/s³) set, the acceleration a is state: the one
    wanted closes the velocity error e = v* - v at e/τ while the jerk limit can still
    unwind it, at sqrt(2 J |e|) beyond (`_braking_speed`), and a moves towards it by at
    most J dt per step (horizontal norm, and |z|): a step of the setpoint is followed
    along an S-curve without overshoot, a smooth one at once. Then the speed
    is limited and p integrated with the mean velocity (trapezoid); the acceleration
    returned is the velocity's change over dt, limits included. Non-finite setpoint
    components are ignored (the vehicle keeps its velocity). A gust (N, 3) m/s
    (`gust_step`) carries the vehicle on top of its own velocity, which its velocity loop
    does not see. A vehicle at the ground (z <= ground) cannot descend. `accel_h`, `accel_v`
    (N,), m/s²: each vehicle's own acceleration limits instead of max_accel_h and
    max_accel_v (an autopilot's take-off climbs, and its hold brakes, gentler than it flies).
    """
    tau = model.time_constant
    v_star = np.array(v_cmd, dtype=float) if a_ff is None else v_cmd + tau * a_ff
    if not np.isfinite(v_star).all():
        v_star = np.where(np.isfinite(v_star), v_star, v)
    if model.max_jerk is None:
        a_new = (v_star - v) * ((1.0 - math.exp(-dt / tau)) / dt)
    else:  # towards the acceleration it can still unwind in time, as fast as the jerk allows
        error = v_star - v
        norm = np.linalg.norm(error, axis=1)
        scale = _braking_speed(norm, 1.0 / tau, model.max_jerk) / np.maximum(norm, 1e-12)
        a_new = error * scale[:, None]
    _limit(
        a_new,
        model.max_accel_h if accel_h is None else accel_h,
        model.max_accel_v if accel_v is None else accel_v,
    )
    if model.max_jerk is not None:
        a_new = _clip_change(a, a_new, model.max_jerk * dt)
    v_new = v + a_new * dt
    _limit(v_new, model.max_speed_h, model.max_speed_v)
    p_new = p + (0.5 * dt) * (v + v_new)
    if gust is not None:
        p_new += gust * dt
    grounded = p_new[:, 2] <= ground
    if grounded.any():
        p_new[grounded, 2] = ground
        v_new[grounded, 2] = np.maximum(v_new[grounded, 2], 0.0)
    return p_new, v_new, (v_new - v) / dt
