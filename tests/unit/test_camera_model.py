"""The camera model on position arrays (`visible`, `footprint`, `World.observe`) and the SITL
camera's use of it (`Cameras`: reported positions in, truth log and reports out)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim_vehicle.camera_link import CameraLinkConfig, Cameras, sitl_camera_urls
from sim_vehicle.codec import MAV
from sim_vehicle.world import World
from vehicle_link.flight_log import read_jsonl
from vehicle_link.frames import enu_to_geodetic
from vehicle_link.laws.camera import CameraConfig, footprint, visible
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import Origin, TargetConfig

TARGET = TargetConfig(position=(0.0, 0.0), velocity=(0.0, 0.0))


def test_visibility_is_the_nadir_cone_within_range() -> None:
    camera = CameraConfig(half_fov=math.radians(30.0), max_range=50.0)
    world = World((TARGET,), 0.0, camera)
    edge = 10.0 * math.tan(camera.half_fov)  # m, the cone's radius at 10 m above the target
    p = np.array(
        [
            [0.0, 0.0, 10.0],  # straight above
            [edge - 0.01, 0.0, 10.0],  # just inside the cone
            [0.0, edge + 0.01, 10.0],  # just outside
            [0.0, 0.0, 49.0],  # in range
            [0.0, 0.0, 51.0],  # beyond max_range
            [0.0, 0.0, -5.0],  # below the target
            [np.nan, np.nan, np.nan],  # position unknown
        ]
    )
    pos, _ = world.truth(0.0)
    seen, rng = visible(p, pos, world.camera)
    assert seen.shape == rng.shape == (7, 1)
    assert seen[:, 0].tolist() == [True, True, False, True, False, False, False]
    np.testing.assert_allclose(rng[:6, 0], np.linalg.norm(p[:6], axis=1))


def test_footprint_is_the_cone_cut_by_the_range() -> None:
    camera = CameraConfig(half_fov=math.radians(45.0), max_range=50.0)
    heights = np.array([10.0, 40.0, 50.0, 60.0, 0.0, -1.0])
    reach = footprint(heights, camera)
    np.testing.assert_allclose(reach[:3], [10.0, 30.0, 0.0], atol=1e-12)  # cone, then range
    assert reach[3:].tolist() == [-math.inf] * 3  # beyond range, on or below the ground
    assert float(footprint(10.0, camera)) == reach[0]


@pytest.mark.parametrize(
    "bad",
    [
        {"half_fov": 0.0},
        {"half_fov": math.pi / 2},
        {"max_range": 0.0},
        {"rate": 0.0},
        {"sigma0": -0.1},
        {"p_detect": 1.5},
        {"p_false": -0.1},
    ],
)
def test_camera_parameters_are_checked(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        CameraConfig(**bad)


def test_observations_have_the_range_dependent_noise() -> None:
    camera = CameraConfig(rate=10.0, p_detect=1.0, sigma0=0.4, sigma_per_m=0.03, sigma_vel=0.1)
    world = World((TARGET,), 0.0, camera, seed=5, recording=False)
    p = np.array([[0.0, 0.0, 20.0], [300.0, 0.0, 20.0], [np.nan, np.nan, np.nan]])
    obs = [o for k in range(4000) for o in world.observe((k + 0.5) / camera.rate, p)]
    assert len(obs) == 4000 and {o.vehicle for o in obs} == {0}  # one camera sees the target
    sigma = camera.sigma0 + camera.sigma_per_m * 20.0
    assert all(o.sigma == sigma and o.distance == 20.0 for o in obs)
    err = np.array([o.measured - o.truth for o in obs])
    assert np.all(err[:, 2] == 0.0)  # on the ground plane
    np.testing.assert_allclose(err[:, :2].std(axis=0), sigma, rtol=0.05)
    assert np.abs(err[:, :2].mean(axis=0)).max() < 4 * sigma / math.sqrt(len(obs))
    v_err = np.array([o.velocity[:2] for o in obs])  # the target stands still
    np.testing.assert_allclose(v_err.std(axis=0), camera.sigma_vel, rtol=0.05)
    assert world.observe(399.96, p) == []  # at most one frame per camera period


def test_false_detections_only_from_known_positions() -> None:
    world = World((), 0.0, CameraConfig(p_false=1.0), seed=2)
    p = np.array([[5.0, 5.0, 10.0], [np.nan, np.nan, np.nan]])
    obs = world.observe(0.0, p)
    assert [(o.vehicle, o.target) for o in obs] == [(0, -1)]
    assert np.hypot(*(obs[0].measured[:2] - 5.0)) <= 10.0 * math.tan(world.camera.half_fov)


def _position(origin: Origin, enu: tuple[float, float, float]) -> object:
    lat, lon, alt = enu_to_geodetic(np.array([enu]), origin)
    return MAV.global_position_int_encode(
        0, int(lat[0] * 1e7), int(lon[0] * 1e7), int(alt[0] * 1000), 0, 0, 0, 0, 0
    )


def test_cameras_see_from_reported_positions_and_log_the_truth(tmp_path: Path) -> None:
    scenario = load_scenario("paper-1")  # target at (5, 5) on z = 0, four vehicles
    log = tmp_path / "truth.jsonl"
    urls = sitl_camera_urls("ardupilot", count=2, offset=3)
    assert urls == ("tcp:127.0.0.1:5792", "tcp:127.0.0.1:5802")  # SERIAL1 of instances 3, 4
    assert sitl_camera_urls("px4", 1, 2) == ("udpout:127.0.0.1:14282",)
    config = CameraLinkConfig(
        scenario,
        "ardupilot",
        urls,
        first=1,
        camera=CameraConfig(p_detect=1.0),
        truth_log=log,
        targets_wait=True,
    )
    cameras = Cameras(config)
    assert cameras.sysids == [2, 3]
    assert {link.config.source_component for link in cameras.links} == {100}
    origin = scenario.origin
    no_fix = MAV.global_position_int_encode(0, 0, 0, 0, 0, 0, 0, 0, 0)
    far = MAV.global_position_int_encode(0, 100_000_000, 85_000_000, 0, 0, 0, 0, 0, 0)
    off_earth = MAV.global_position_int_encode(0, 950_000_000, 0, 0, 0, 0, 0, 0, 0)
    for msg in (no_fix, far, off_earth):
        cameras.on_position(0, msg)
    cameras.on_position(1, _position(origin, (5.0, 5.0, 10.0)))  # vehicle 3 over the target
    assert cameras.dropped() == {(2, "no fix"): 1, (2, "too far"): 1, (2, "not a position"): 1}
    cameras.step(0.0)
    assert cameras.sent == 1  # the one camera with the target in view
    cameras.start_targets()
    cameras.step(5.0)  # the position is 5 s old: unknown, nothing seen
    assert cameras.sent == 1
    assert cameras.truth is not None
    cameras.truth.close()
    lines, _ = read_jsonl(log)
    assert lines[0] == {"log": "truth", "rate": 10.0, "speedup": 1.0, "vehicle_source": "reported"}
    assert lines[1]["vehicles"][0] is None
    np.testing.assert_allclose(lines[1]["vehicles"][1], [5.0, 5.0, 10.0], atol=0.01)
    assert lines[1]["targets"] == [[5.0, 5.0, 0.0]]
    assert lines[2]["event"] == "targets-start" and lines[2]["t"] == 0.0
    assert lines[3]["vehicles"] == [None, None]
