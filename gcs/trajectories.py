"""Recorded trajectories of a run and their on-disk form (`trajectories.npz`).

The .npz file holds one array per `Trajectory` field, under the field's name:

    t          (T,)       s, simulated time of each sample
    p          (T, N, 3)  m, drone positions, mission frame (ENU)
    v          (T, N, 3)  m/s, drone velocities, ENU
    v_cmd      (T, N, 3)  m/s, velocity setpoints after the envelope, ENU
    p_c        (T, 3)     m, formation centre (virtual, or the leader's position)
    p_t        (T, 3)     m, ground-truth target position (z = terrain height)
    v_t        (T, 3)     m/s, ground-truth target velocity
    sphere     (N,)       bool, drones that form the sphere (False for a leader)
    clips      (T, N)     int, envelope stages that clipped each setpoint (bit i = Clip(i))
    obstacle_centres       (K, 3) m;  obstacle_half_extents (K, 3) m
    r_a, r_d, margin       ()     m, sphere radius, orbit radius, ellipse margin
    scenario               ()     str, scenario name
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Trajectory:
    """One run, sampled at a fixed period; shapes as in the module docstring."""

    t: Array
    p: Array
    v: Array
    v_cmd: Array
    p_c: Array
    p_t: Array
    v_t: Array
    sphere: NDArray[np.bool_]
    clips: NDArray[np.int64]
    obstacle_centres: Array
    obstacle_half_extents: Array
    r_a: float
    r_d: float
    margin: float
    scenario: str

    def save(self, path: Path) -> None:
        """Write every field to an uncompressed .npz file at path."""
        arrays: dict[str, Any] = {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}
        np.savez(path, **arrays)

    @classmethod
    def load(cls, path: Path) -> Trajectory:
        """Read a file written by `save`."""
        with np.load(path, allow_pickle=False) as data:
            values = {f.name: data[f.name] for f in fields(cls)}
        for name in ("r_a", "r_d", "margin"):
            values[name] = float(values[name])
        values["scenario"] = str(values["scenario"])
        return cls(**values)
