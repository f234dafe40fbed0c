"""The world: camera observations only while the target is in view, with the configured noise."""

from __future__ import annotations

import numpy as np
import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as dialect

from sim_vehicle.telemetry import camera_tracking_geo_status
from tests.emulator.harness import POS_MASK, Bench
from vehicle_link.laws.avoidance import box_clearance
from vehicle_link.laws.camera import CameraConfig
from vehicle_link.mission.loader import load_scenario

HEIGHT = 20.0


def test_camera_noise_visibility_and_ground_truth() -> None:
    camera = CameraConfig(rate=50.0, p_detect=1.0, sigma0=0.5, sigma_per_m=0.05)
    scenario = load_scenario("paper-1")
    b = Bench(count=1, scenario=scenario, camera=camera, seed=7)
    world, fleet = b.em.world, b.fleet
    target = np.array([*scenario.targets[0].position, scenario.terrain_height])
    b.airborne(0, alt=HEIGHT)
    # Hover right above the target (local NED of vehicle 0, whose home is its start).
    north, east = target[1] - fleet.home[0, 1], target[0] - fleet.home[0, 0]
    b.local(0, POS_MASK, pos=(north, east, -HEIGHT))
    b.run(20.0)
    first = len(world.record.observations)
    b.run(25.0)
    obs = world.record.observations[first:]
    assert len(obs) >= 1000
    err = np.array([o.measured[:2] - o.truth[:2] for o in obs])
    sigma = camera.sigma0 + camera.sigma_per_m * HEIGHT
    assert np.all(np.abs(err.std(axis=0) / sigma - 1.0) < 0.10)
    assert np.abs(err.mean(axis=0)).max() < 0.1 * sigma
    np.testing.assert_allclose(obs[0].truth, target)

    # The MAVLink message carries the measurement (degE7 rounding: ~1 cm).
    msg = camera_tracking_geo_status(obs[-1], b.em.origin, camera.sigma_vel)
    gcs = dialect.MAVLink(None, 1, 1)
    decoded = dialect.MAVLink(None).parse_buffer(msg.pack(gcs))[0]
    assert decoded.get_msgId() == 276 and decoded.h_acc == np.float32(sigma)
    o = b.em.origin
    e, n, _ = pymap3d.geodetic2enu(decoded.lat * 1e-7, decoded.lon * 1e-7, decoded.alt,
                                   o.lat, o.lon, o.alt)  # fmt: skip
    np.testing.assert_allclose([e, n], obs[-1].measured[:2], atol=0.02)
    assert decoded.dist == np.float32(obs[-1].distance)

    # Fly 40 m away (outside the 35° cone at 20 m): no observations at all.
    b.local(0, POS_MASK, pos=(north, east + 40.0, -HEIGHT))
    b.run(15.0)
    before = len(world.record.observations)
    b.run(5.0)
    assert len(world.record.observations) == before
    # Back over the target: observations resume.
    b.local(0, POS_MASK, pos=(north, east, -HEIGHT))
    b.run(15.0)
    assert len(world.record.observations) > before + 100
    # Ground truth is recorded for every camera frame.
    assert len(world.record.t) == len(world.record.targets) > 2000


def test_no_observations_on_the_ground_or_without_detection() -> None:
    scenario = load_scenario("paper-1")
    b = Bench(count=2, scenario=scenario, camera=CameraConfig(p_detect=0.0))
    b.run(5.0)
    assert b.em.world.record.observations == []


def test_false_detections_fall_in_the_footprint() -> None:
    camera = CameraConfig(rate=50.0, p_detect=0.0, p_false=0.5)
    b = Bench(count=1, scenario=load_scenario("paper-1"), camera=camera, seed=3)
    b.airborne(0, alt=10.0)
    b.run(10.0)
    false = [o for o in b.em.world.record.observations if o.target == -1]
    assert len(false) > 100
    horiz = np.array([np.hypot(*(o.measured[:2] - b.fleet.p[0, :2])) for o in false[-50:]])
    assert horiz.max() <= 10.0 * np.tan(camera.half_fov) + 0.1


def test_obstacle_clearance_is_recorded() -> None:
    from sim_vehicle.world import World

    scenario = load_scenario("paper-3")  # box centre (20, 20, 10), half-extents (2, 3, 3)
    world = World(scenario.targets, 0.0, CameraConfig(), obstacles=scenario.obstacles)
    p = np.array([[20.0, 20.0, 10.0], [25.0, 20.0, 10.0], [20.0, 20.0, 17.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(
        box_clearance(p, world.obstacles)[:3], [-2.0, 3.0, 4.0]
    )  # inside: depth to the nearest face
    b = Bench(count=2, scenario=scenario)
    b.run(1.0)
    rec = b.em.world.record
    assert len(rec.clearance) == len(rec.vehicles) == len(rec.t) > 3
    assert np.all(rec.clearance[-1] > 0)
