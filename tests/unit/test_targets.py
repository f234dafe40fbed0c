"""Ground-target motion: constant velocity, waypoint paths and seeded random manoeuvres."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.strategies import SETTINGS
from vehicle_link.mission.schema import TargetConfig
from vehicle_link.mission.targets import MANOEUVRE_PERIOD, manoeuvre_offset, path_state

SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])


def test_constant_velocity_and_terrain() -> None:
    p, v = TargetConfig(position=(5.0, 5.0), velocity=(2.0, -2.0)).state_at(3.0, terrain=1.5)
    np.testing.assert_allclose(p, [11.0, -1.0, 1.5])
    np.testing.assert_allclose(v, [2.0, -2.0, 0.0])


def test_path_is_flown_at_constant_speed_and_stops_at_the_end() -> None:
    p, v = path_state(SQUARE, 2.0, 7.5, loop=False)  # 15 m: half-way up the second leg
    np.testing.assert_allclose(p, [10.0, 5.0])
    np.testing.assert_allclose(v, [0.0, 2.0])
    p, v = path_state(SQUARE, 2.0, 100.0, loop=False)
    np.testing.assert_allclose(p, [0.0, 10.0])
    np.testing.assert_allclose(v, [0.0, 0.0])


def test_looping_path_goes_round() -> None:
    p, _ = path_state(SQUARE, 2.0, 20.0 + 1.0, loop=True)  # one lap is 40 m = 20 s
    np.testing.assert_allclose(p, [2.0, 0.0])
    p, v = path_state(SQUARE, 2.0, 17.5, loop=True)  # on the closing leg, heading south
    np.testing.assert_allclose(p, [0.0, 5.0])
    np.testing.assert_allclose(v, [0.0, -2.0])


@SETTINGS
@given(t=st.floats(0.0, 60.0))
def test_path_speed_and_position_agree(t: float) -> None:
    """Finite differences of the position equal the reported velocity (off the corners)."""
    h = 1e-4
    p0, v = path_state(SQUARE, 1.5, t, loop=True)
    p1, v1 = path_state(SQUARE, 1.5, t + h, loop=True)
    if np.allclose(v, v1):  # not across a corner
        np.testing.assert_allclose((p1 - p0) / h, v, atol=1e-6)
    assert np.hypot(*v) == pytest.approx(1.5)


def test_manoeuvres_are_seeded_continuous_and_integrate() -> None:
    a1, a2, b = (manoeuvre_offset(0.5, seed, 30.0) for seed in (1, 1, 2))
    np.testing.assert_array_equal(a1[0], a2[0])
    assert not np.allclose(a1[0], b[0])
    for t in np.arange(0.5, 30.0, 0.7):  # velocity is continuous, position its integral
        h = 1e-5
        p0, v0 = manoeuvre_offset(0.5, 3, float(t))
        p1, v1 = manoeuvre_offset(0.5, 3, float(t) + h)
        np.testing.assert_allclose(v1, v0, atol=1e-4)
        np.testing.assert_allclose((p1 - p0) / h, v0, atol=1e-3)
    # the accelerations have the configured spread (many periods, one seed)
    t = 4000 * MANOEUVRE_PERIOD
    _, v = manoeuvre_offset(1.0, 5, t)
    assert np.all(np.abs(v) < 5 * np.sqrt(4000) * MANOEUVRE_PERIOD)


def test_manoeuvring_target_adds_to_its_velocity() -> None:
    quiet = TargetConfig(position=(0.0, 0.0), velocity=(1.0, 0.0))
    wild = TargetConfig(position=(0.0, 0.0), velocity=(1.0, 0.0), manoeuvre=0.5, seed=4)
    assert not np.allclose(quiet.state_at(20.0)[0], wild.state_at(20.0)[0])
    np.testing.assert_allclose(quiet.state_at(0.0)[0], wild.state_at(0.0)[0])


def test_path_target_validation() -> None:
    with pytest.raises(ValueError, match="speed: a waypoint path needs"):
        TargetConfig(position=(0.0, 0.0), waypoints=((1.0, 1.0),))
    with pytest.raises(ValueError, match="waypoints: a path target has no velocity"):
        TargetConfig(position=(0.0, 0.0), velocity=(1.0, 0.0), waypoints=((1.0, 1.0),), speed=1)
    target = TargetConfig(position=(0.0, 0.0), waypoints=((10.0, 0.0),), speed=2.0)
    np.testing.assert_allclose(target.state_at(2.0)[0], [4.0, 0.0, 0.0])


def test_target_kinds_from_a_scenario_file() -> None:
    from importlib import resources

    from vehicle_link.errors import FileError
    from vehicle_link.mission.loader import parse_scenario

    base = resources.files("vehicle_link.mission").joinpath("scenarios", "paper-1.toml")
    text = base.read_text().replace(
        "velocity = [0.0, 0.0]",
        "waypoints = [[10.0, 5.0], [10.0, 20.0]]\nspeed = 2.0\nloop = true",
    )
    target = parse_scenario(text, "path.toml").targets[0]
    assert target.waypoints == ((10.0, 5.0), (10.0, 20.0)) and target.loop
    with pytest.raises(FileError, match=r"path.toml: targets\[0\].speed: a waypoint path"):
        parse_scenario(text.replace("speed = 2.0", "speed = 0.0"), "path.toml")
