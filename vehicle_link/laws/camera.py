"""The downward tracking camera: its parameters and what it sees.

A nadir-pointing camera at p (ENU, m) sees a point q when q lies inside the cone of
half-angle `half_fov` (rad) around straight down and within `max_range` (m) of p: with
down = p_z - q_z and horiz = |(q - p)_xy|, the rule is

    down > 0  and  horiz <= down · tan(half_fov)  and  |q - p| <= max_range.

The emulator simulates it (`sim_vehicle.world`); the preflight checks reason with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class CameraConfig:
    """Downward tracking camera: half_fov rad, max_range m, rate Hz (simulated), noise σ (m)
    = sigma0 + sigma_per_m · range, velocity noise σ (m/s), false detections per frame."""

    half_fov: float = math.radians(35.0)
    max_range: float = 80.0
    rate: float = 5.0
    p_detect: float = 0.95
    sigma0: float = 0.3
    sigma_per_m: float = 0.02
    sigma_vel: float = 0.2
    p_false: float = 0.0

    def __post_init__(self) -> None:
        if not 0 < self.half_fov < math.pi / 2:
            raise ValueError("half_fov: must be within (0, π/2) rad")
        if not (self.max_range > 0 and self.rate > 0 and self.sigma0 >= 0):
            raise ValueError("max_range, rate: must be > 0; sigma0 >= 0")
        if not (0 <= self.p_detect <= 1 and 0 <= self.p_false <= 1):
            raise ValueError("p_detect, p_false: must be probabilities")


def cone_radius(down: ArrayLike, camera: CameraConfig) -> Array:
    """Radius (m) of the view cone `down` m below the camera: down · tan(half_fov)."""
    return np.asarray(np.asarray(down, dtype=float) * math.tan(camera.half_fov), dtype=float)


def visible(p: Array, q: Array, camera: CameraConfig) -> tuple[BoolArray, Array]:
    """(N, M) in-view mask and ranges |q - p| (m) of the M points q (M, 3) from cameras at
    p (N, 3), ENU m (module docstring); a camera whose row is not finite sees nothing."""
    rel = q[None, :, :] - p[:, None, :]  # (N, M, 3)
    rng = np.linalg.norm(rel, axis=2)
    down = -rel[:, :, 2]
    horiz = np.hypot(rel[:, :, 0], rel[:, :, 1])
    in_cone = (down > 0) & (horiz <= cone_radius(down, camera))
    seen: BoolArray = in_cone & (rng <= camera.max_range)  # NaN compares False
    return seen, rng


def footprint(height: ArrayLike, camera: CameraConfig) -> Array:
    """Horizontal reach (m) on the ground of a camera `height` m above it: the cone's radius,
    cut by the range to min(height · tan(half_fov), sqrt(max_range² - height²)); -inf where
    it sees nothing (on or below the ground, or the ground beyond its range)."""
    h = np.asarray(height, dtype=float)
    sees = (h > 0) & (h <= camera.max_range)
    ranged = np.sqrt(np.where(sees, camera.max_range**2 - h**2, 0.0))
    return np.asarray(np.where(sees, np.minimum(cone_radius(h, camera), ranged), -np.inf))
