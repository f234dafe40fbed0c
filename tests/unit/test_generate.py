"""Missions for large swarms (`vehicle_link.mission.generate`, `swarm scale`): scaled from
each built-in scenario, they keep the base's spacing on the sphere and its radial
stiffness, fit their altitude band and fence, pass the preflight, and fly a formation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gcs.metrics import pairwise_min_distance
from gcs.recording import SCENARIO_FILE
from gcs.simulate import SimOptions, simulate
from gcs.up import UpOptions, flight_folder
from tests.test_cli import _swarm
from vehicle_link.laws.formation import thomson_ratio
from vehicle_link.mission.generate import grid_starts, scaled_scenario, sphere_radius
from vehicle_link.mission.loader import builtin_names, load_scenario
from vehicle_link.mission.preflight import check, errors, thomson_spacing


@pytest.mark.parametrize("count", [7, 100])
@pytest.mark.parametrize("base", builtin_names())
def test_a_scaled_mission_keeps_the_spacing_and_the_stiffness(
    base: str, count: int, tmp_path: Path
) -> None:
    original = load_scenario(base)
    path, scaled = scaled_scenario(base, count, tmp_path)
    assert path == tmp_path / f"{base}-{count}.toml" and load_scenario(path) == scaled
    assert scaled.n_vehicles == count
    members = int(scaled.sphere_members().sum())
    spacing = thomson_spacing(int(original.sphere_members().sum())) * original.laws.r_a
    assert math.isclose(thomson_spacing(members) * scaled.laws.r_a, spacing, rel_tol=1e-9)
    assert math.isclose(scaled.laws.radial_stiffness, original.laws.radial_stiffness)
    assert scaled.laws.k_r == original.laws.k_r
    starts = scaled.start_positions()
    gap = pairwise_min_distance(starts[None, :, :])
    assert gap is not None and gap >= 2 * scaled.envelope.min_separation - 1e-9
    env, altitude = scaled.envelope, scaled.guidance.altitude
    assert env.altitude_floor + scaled.laws.r_a < altitude < env.altitude_ceiling - scaled.laws.r_a
    assert np.all(np.abs(starts[:, 2] - altitude) <= 0.3 + 1e-9)
    assert errors(check(scaled)) == [], [f.line() for f in check(scaled)]
    assert scaled.targets == original.targets and scaled.obstacles == original.obstacles


@pytest.mark.parametrize("rate", [20.0, 100.0])
def test_a_rate_below_the_bases_keeps_the_sampled_loops_kt(rate: float, tmp_path: Path) -> None:
    """100 vehicles at 20 Hz (paper-1 flies 50): K follows the rate, K·T stays the base's and
    the preflight accepts it; a faster rate keeps K."""
    base = load_scenario("paper-1")
    _, scaled = scaled_scenario("paper-1", 100, tmp_path, rate=rate)
    assert scaled.formation.setpoint_rate == rate
    slower = min(1.0, rate / base.formation.setpoint_rate)
    stiffness = base.laws.radial_stiffness * slower
    assert math.isclose(scaled.laws.radial_stiffness, stiffness, rel_tol=1e-12)
    assert errors(check(scaled)) == [], [f.line() for f in check(scaled)]
    assert f"{rate:g} Hz" in scaled.description
    with pytest.raises(ValueError, match=r"^rate: must be a finite number > 0 Hz"):
        scaled_scenario("paper-1", 10, tmp_path, rate=0.0)


def test_the_grid_and_the_radius() -> None:
    grid = grid_starts(10, np.array([5.0, -1.0]), 20.0, 2.0)
    assert grid.shape == (10, 3)
    box = (grid[:, :2].min(axis=0) + grid[:, :2].max(axis=0)) / 2  # 4 columns, 3 rows
    np.testing.assert_allclose(box, [5.0, -1.0])
    assert pairwise_min_distance(grid[None, :, :2]) == pytest.approx(2.0)
    assert set(np.round(grid[:, 2], 6)) == {19.7, 20.0, 20.3}
    assert math.isclose(sphere_radius(4, 3.0) * thomson_spacing(4), 3.0)


def test_a_scaled_swarm_flies_its_formation(tmp_path: Path) -> None:
    """paper-1 scaled to 12 vehicles, headless: the icosahedron on the new sphere, no two
    drones ever closer than the envelope's separation."""
    _, scaled = scaled_scenario("paper-1", 12, tmp_path)
    traj = simulate(scaled, SimOptions(duration=40.0))
    ratio = thomson_ratio(traj.p[-1:], traj.p_c[-1:])
    assert ratio is not None and ratio[0] < 1.01, ratio
    closest = pairwise_min_distance(traj.p)
    assert closest is not None and closest > scaled.envelope.min_separation
    radius = np.linalg.norm(traj.p[-1] - traj.p_c[-1], axis=1)
    np.testing.assert_allclose(radius, scaled.laws.r_a, atol=0.2)


def test_swarm_scale_writes_a_mission_that_swarm_check_accepts(tmp_path: Path) -> None:
    out = ("--out", str(tmp_path))
    done = _swarm("scale", "paper-2", "--count", "30", *out)
    assert done.returncode == 0, done.stderr
    assert "paper-2-30.toml: 0 errors" in done.stdout
    checked = _swarm("check", str(tmp_path / "paper-2-30.toml"))
    assert checked.returncode == 0, checked.stdout
    bad = _swarm("scale", "paper-2", "--count", "1", *out)
    assert bad.returncode == 2 and bad.stderr.startswith("swarm: error: --count: "), bad.stderr
    slow = _swarm("scale", "paper-2", "--count", "10", "--rate", "-5", *out)
    assert slow.returncode == 2 and slow.stderr.startswith("swarm: error: --rate: "), slow.stderr
    tight = _swarm("scale", "paper-2", "--count", "10", "--spacing", "0.3", *out)
    assert tight.returncode == 1 and "ERROR laws.r_a" in tight.stdout, tight.stdout


def test_swarm_up_count_flies_the_scaled_mission(tmp_path: Path) -> None:
    """`swarm up SCENARIO --count N`: the flight folder holds the scenario scaled to N (what
    every process of the flight reads); a count under 2 is refused as an option."""
    folder = flight_folder(UpOptions(scenario="paper-1", out=tmp_path, count=7))
    assert folder.name.startswith("paper-1-7-")
    mission = load_scenario(folder / SCENARIO_FILE)
    assert mission == scaled_scenario("paper-1", 7, tmp_path)[1]
    with pytest.raises(ValueError, match=r"^count: a swarm needs at least 2 vehicles"):
        UpOptions(scenario="paper-1", count=1)
    with pytest.raises(ValueError, match=r"^rate: sets the rate of a scaled mission"):
        UpOptions(scenario="paper-1", rate=20.0)
    slow = flight_folder(UpOptions(scenario="paper-1", out=tmp_path, count=7, rate=20.0))
    assert load_scenario(slow / SCENARIO_FILE).formation.setpoint_rate == 20.0
