"""The simulated world: ground targets (ground truth), obstacle boxes (clearance is recorded)
and each vehicle's downward camera.

Targets follow the scenario (`TargetConfig.state_at`, ENU on the terrain plane). Each vehicle
carries a nadir-pointing tracking camera; a target is in view when it lies inside the cone of
half-angle `half_fov` (rad) around straight down and within `max_range` (m) of the vehicle.
A target in view is detected with probability `p_detect`; the reported ground position has
Gaussian horizontal noise of σ = sigma0 + sigma_per_m · range per axis (m). Everything is
computed for all vehicles at once, from their (N, 3) ENU positions: the emulator's true
positions, or the positions real autopilots report (`sim_vehicle.camera_link`); a row that
is not finite (position unknown) sees nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_vehicle.dynamics import Array
from sim_vehicle.fleet import BoolArray
from vehicle_link.mission.schema import ObstacleConfig, TargetConfig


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


@dataclass(frozen=True)
class Observation:
    """One camera report: vehicle row, target index (-1 = false detection), measured and
    true ground position (ENU m), target velocity measured (ENU m/s), σ (m), range (m)."""

    t: float
    vehicle: int
    target: int
    measured: Array
    truth: Array
    velocity: Array
    sigma: float
    distance: float


@dataclass
class Record:
    """Ground truth and every observation made, for evaluation."""

    t: list[float] = field(default_factory=list)
    targets: list[Array] = field(default_factory=list)
    vehicles: list[Array] = field(default_factory=list)  # (N, 3) ENU positions per frame
    clearance: list[Array] = field(default_factory=list)  # (N,) m to the nearest box, <0 inside
    observations: list[Observation] = field(default_factory=list)

    def save(self, path: str) -> None:
        """Write the record as .npz: t (K,), targets (K, M, 3) ENU m; per observation: obs_t,
        obs_vehicle, obs_target (-1 false), obs_measured / obs_truth (., 3), obs_sigma."""
        obs = self.observations
        np.savez_compressed(
            path,
            t=np.array(self.t),
            targets=np.array(self.targets).reshape(len(self.t), -1, 3),
            vehicles=np.array(self.vehicles).reshape(len(self.t), -1, 3),
            clearance=np.array(self.clearance).reshape(len(self.t), -1),
            obs_t=np.array([o.t for o in obs]),
            obs_vehicle=np.array([o.vehicle for o in obs], dtype=int),
            obs_target=np.array([o.target for o in obs], dtype=int),
            obs_measured=np.array([o.measured for o in obs]).reshape(-1, 3),
            obs_truth=np.array([o.truth for o in obs]).reshape(-1, 3),
            obs_sigma=np.array([o.sigma for o in obs]),
        )


class World:
    """Targets and cameras; `observe` runs every vehicle's camera at once."""

    def __init__(
        self,
        targets: tuple[TargetConfig, ...],
        terrain: float,
        camera: CameraConfig,
        seed: int = 0,
        obstacles: tuple[ObstacleConfig, ...] = (),
        recording: bool = True,
    ) -> None:
        self.recording = recording
        self.targets, self.terrain, self.camera = targets, terrain, camera
        self.box_centres = np.array([o.centre for o in obstacles], dtype=float).reshape(-1, 3)
        self.box_half = np.array([o.half_extents for o in obstacles], dtype=float).reshape(-1, 3)
        self.rng = np.random.default_rng(seed)
        self.record = Record()
        self.next_frame = 0.0
        #: simulated time (s) the targets' scenario clock started; None: still waiting
        self.targets_start: float | None = 0.0

    def truth(self, t: float) -> tuple[Array, Array]:
        """Target positions and velocities (M, 3), ENU, at simulated time t (s); a target
        whose clock has not started waits at its start, still."""
        if not self.targets:
            return np.zeros((0, 3)), np.zeros((0, 3))
        start = self.targets_start
        local = 0.0 if start is None else max(t - start, 0.0)
        states = [tgt.state_at(local, self.terrain) for tgt in self.targets]
        vel = np.array([s[1] for s in states]) * (0.0 if start is None else 1.0)
        return np.array([s[0] for s in states]), vel

    def clearance(self, p: Array) -> Array:
        """(N,) distance (m) from each position to the nearest obstacle box; negative inside
        (minus the depth to the nearest face); +inf without obstacles."""
        if not len(self.box_centres):
            return np.full(p.shape[0], np.inf)
        d = np.abs(p[:, None, :] - self.box_centres[None, :, :]) - self.box_half[None, :, :]
        outside = np.linalg.norm(np.maximum(d, 0.0), axis=2)
        inside = np.minimum(d.max(axis=2), 0.0)
        dist: Array = (outside + inside).min(axis=1)
        return dist

    def visible(self, p: Array, pos: Array) -> tuple[BoolArray, Array]:
        """(N, M) in-view mask and ranges (m) of the M targets at pos (M, 3) from vehicles at
        p (N, 3), ENU m; a vehicle whose row is not finite sees nothing."""
        rel = pos[None, :, :] - p[:, None, :]  # (N, M, 3)
        rng = np.linalg.norm(rel, axis=2)
        down = -rel[:, :, 2]
        horiz = np.hypot(rel[:, :, 0], rel[:, :, 1])
        in_cone = (down > 0) & (horiz <= down * math.tan(self.camera.half_fov))
        seen: BoolArray = in_cone & (rng <= self.camera.max_range)  # NaN compares False
        return seen, rng

    def observe(self, t: float, p: Array) -> list[Observation]:
        """Camera frames due at time t (s; at most one per camera period) of the vehicles at
        p (N, 3), ENU m (row i = vehicle i)."""
        if t < self.next_frame:
            return []
        self.next_frame = max(self.next_frame + 1.0 / self.camera.rate, t)
        cam = self.camera
        pos, vel = self.truth(t)
        if self.recording:
            self.record.t.append(t)
            self.record.targets.append(pos)
            self.record.vehicles.append(p.copy())
            self.record.clearance.append(self.clearance(p))
        out: list[Observation] = []
        if len(pos):
            seen, rng = self.visible(p, pos)
            seen = seen & (self.rng.random(seen.shape) < cam.p_detect)
            for i, j in zip(*np.nonzero(seen), strict=True):
                sigma = cam.sigma0 + cam.sigma_per_m * float(rng[i, j])
                noise = np.zeros(3)
                noise[:2] = self.rng.normal(0.0, sigma, 2)
                v_noise = np.zeros(3)
                v_noise[:2] = self.rng.normal(0.0, cam.sigma_vel, 2)
                out.append(
                    Observation(
                        t, int(i), int(j), pos[j] + noise, pos[j].copy(), vel[j] + v_noise,
                        sigma, float(rng[i, j]),
                    )
                )  # fmt: skip
        if cam.p_false > 0:
            known = np.isfinite(p).all(axis=1)
            for i in np.flatnonzero(known & (self.rng.random(len(p)) < cam.p_false)):
                out.append(self._false(p[i], int(i), t))
        if self.recording:
            self.record.observations.extend(out)
        return out

    def _false(self, p: Array, i: int, t: float) -> Observation:
        """A false detection somewhere in the footprint of vehicle i, at p (3,) ENU m."""
        h = max(float(p[2]) - self.terrain, 0.1)
        radius = h * math.tan(self.camera.half_fov) * math.sqrt(self.rng.random())
        angle = self.rng.random() * 2 * math.pi
        point = np.array(
            [p[0] + radius * math.cos(angle), p[1] + radius * math.sin(angle), self.terrain]
        )
        dist = float(np.linalg.norm(point - p))
        sigma = self.camera.sigma0 + self.camera.sigma_per_m * dist
        return Observation(t, i, -1, point, point, np.zeros(3), sigma, dist)
