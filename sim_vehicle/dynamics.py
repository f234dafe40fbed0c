"""Point-mass multirotor dynamics shared by the emulator and the headless simulator.

State per vehicle: position p (m) and velocity v (m/s), ENU, arrays (N, 3). The vehicle
tracks a velocity setpoint with a first-order response of time constant τ, with separate
horizontal and vertical acceleration and speed limits, and stays on or above the ground.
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


def _limit_horizontal(x: Array, limit: float) -> None:
    """Scale rows of x (N, 3) in place so that |(x, y)| <= limit."""
    norm = np.hypot(x[:, 0], x[:, 1])
    over = norm > limit
    if over.any():
        x[over, :2] *= (limit / norm[over])[:, None]


def gust_step(gust: Array, model: VehicleModel, dt: float, rng: np.random.Generator) -> Array:
    """Advance the wind gusts (N, 3), m/s: an Ornstein-Uhlenbeck process per axis with
    standard deviation wind_sigma and correlation time wind_tau, discretised exactly:
    g' = g e^(-dt/τ) + σ sqrt(1 - e^(-2 dt/τ)) ξ, ξ ~ N(0, 1). Zero sigma: zero gusts."""
    if model.wind_sigma == 0.0:
        return np.zeros_like(gust)
    decay = math.exp(-dt / model.wind_tau)
    kick = model.wind_sigma * math.sqrt(1.0 - decay * decay)
    return np.asarray(gust * decay + kick * rng.standard_normal(gust.shape), dtype=float)


def step(
    p: Array,
    v: Array,
    v_cmd: Array,
    model: VehicleModel,
    dt: float,
    ground: float = 0.0,
    a_ff: Array | None = None,
    gust: Array | None = None,
) -> tuple[Array, Array]:
    """Advance (p, v) by dt seconds towards the setpoint v_cmd; returns new (p, v).

    The velocity loop is τ v̇ = (v_cmd - v) + τ a_ff, a_ff (N, 3) being an optional
    acceleration feed-forward (m/s^2) as sent with a velocity+acceleration setpoint. Its
    unconstrained response v' = v* + (v - v*) exp(-dt/τ), v* = v_cmd + τ a_ff, is exact;
    the implied acceleration is then limited (horizontal norm <= max_accel_h, |a_z| <=
    max_accel_v), the speed limited, and p integrated with the mean velocity (trapezoid).
    Non-finite setpoint components are ignored (the vehicle keeps its velocity). A gust
    (N, 3) m/s (`gust_step`) carries the vehicle on top of its own velocity, which its
    velocity loop does not see. A vehicle at the ground (z <= ground) cannot descend.
    """
    tau = model.time_constant
    v_star = np.array(v_cmd, dtype=float)
    if a_ff is not None:
        v_star += tau * a_ff
    if not np.isfinite(v_star).all():
        v_star = np.where(np.isfinite(v_star), v_star, v)
    a = (v_star - v) * ((1.0 - math.exp(-dt / tau)) / dt)
    _limit_horizontal(a, model.max_accel_h)
    a[:, 2] = np.minimum(np.maximum(a[:, 2], -model.max_accel_v), model.max_accel_v)
    v_new = v + a * dt
    _limit_horizontal(v_new, model.max_speed_h)
    v_new[:, 2] = np.minimum(np.maximum(v_new[:, 2], -model.max_speed_v), model.max_speed_v)
    p_new = p + (0.5 * dt) * (v + v_new)
    if gust is not None:
        p_new += gust * dt
    grounded = p_new[:, 2] <= ground
    if grounded.any():
        p_new[grounded, 2] = ground
        v_new[grounded, 2] = np.maximum(v_new[grounded, 2], 0.0)
    return p_new, v_new
