"""The simulated world: ground targets (ground truth), obstacle boxes (clearance is recorded)
and each vehicle's downward camera.

Targets follow the scenario (`TargetConfig.state_at`, ENU on the terrain plane). Each vehicle
carries a nadir-pointing tracking camera (`vehicle_link.laws.camera`: what it sees, its
footprint). A target in view is detected with probability `p_detect`; the reported ground
position has Gaussian horizontal noise of σ = sigma0 + sigma_per_m · range per axis (m).
Everything is computed for all vehicles at once, from their (N, 3) ENU positions: the
emulator's true positions, or the positions real autopilots report (`sim_vehicle.camera_link`);
a row that is not finite (position unknown) sees nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_vehicle.dynamics import Array
from vehicle_link.laws.avoidance import Obstacles, box_clearance
from vehicle_link.laws.camera import CameraConfig, cone_radius, visible
from vehicle_link.mission.schema import ObstacleConfig, TargetConfig


@dataclass(frozen=True)
class CameraReport:
    """One simulated camera report, with its ground truth: vehicle row, target index (-1 =
    false detection), measured and true ground position (ENU m), target velocity measured
    (ENU m/s), σ (m), range (m). The agent turns what the autopilot relays of it into the
    bus's `Observation`, which holds no truth."""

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
    """Ground truth and every camera report made, for evaluation."""

    t: list[float] = field(default_factory=list)
    targets: list[Array] = field(default_factory=list)
    vehicles: list[Array] = field(default_factory=list)  # (N, 3) ENU positions per frame
    clearance: list[Array] = field(default_factory=list)  # (N,) m to the nearest box, <0 inside
    observations: list[CameraReport] = field(default_factory=list)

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
        self.obstacles = Obstacles(
            np.array([o.centre for o in obstacles], dtype=float).reshape(-1, 3),
            np.array([o.half_extents for o in obstacles], dtype=float).reshape(-1, 3),
        )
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

    def observe(self, t: float, p: Array) -> list[CameraReport]:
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
            self.record.clearance.append(box_clearance(p, self.obstacles))
        out: list[CameraReport] = []
        if len(pos):
            seen, rng = visible(p, pos, cam)
            seen = seen & (self.rng.random(seen.shape) < cam.p_detect)
            for i, j in zip(*np.nonzero(seen), strict=True):
                sigma = cam.sigma0 + cam.sigma_per_m * float(rng[i, j])
                noise = np.zeros(3)
                noise[:2] = self.rng.normal(0.0, sigma, 2)
                v_noise = np.zeros(3)
                v_noise[:2] = self.rng.normal(0.0, cam.sigma_vel, 2)
                out.append(
                    CameraReport(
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

    def _false(self, p: Array, i: int, t: float) -> CameraReport:
        """A false detection somewhere on the terrain inside the view cone of vehicle i, at
        p (3,) ENU m (its height floored at 0.1 m)."""
        h = max(float(p[2]) - self.terrain, 0.1)
        radius = float(cone_radius(h, self.camera)) * math.sqrt(self.rng.random())
        angle = self.rng.random() * 2 * math.pi
        point = np.array(
            [p[0] + radius * math.cos(angle), p[1] + radius * math.sin(angle), self.terrain]
        )
        dist = float(np.linalg.norm(point - p))
        sigma = self.camera.sigma0 + self.camera.sigma_per_m * dist
        return CameraReport(t, i, -1, point, point, np.zeros(3), sigma, dist)
