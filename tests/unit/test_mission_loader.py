"""Scenario files: built-ins load, and every kind of bad input is one clear line."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from vehicle_link.errors import FileError
from vehicle_link.mission.loader import builtin_names, load_scenario

BUILTIN = ("paper-1", "paper-2", "paper-3", "paper-4")


def test_builtins_are_the_four_paper_scenarios() -> None:
    assert tuple(builtin_names()) == BUILTIN


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_loads_with_paper_values(name: str) -> None:
    s = load_scenario(name)
    assert s.name == name
    assert (s.laws.r_a, s.laws.k_s, s.laws.k_r, s.guidance.r_d) == (2.0, 5.0, 5.0, 1.5)
    assert s.n_vehicles in (4, 5)


def test_paper_scenario_specifics() -> None:
    assert load_scenario("paper-2").targets[0].velocity == (2.0, -2.0)
    p3 = load_scenario("paper-3")
    assert p3.formation.mode == "leader"
    assert p3.vehicles[p3.formation.leader].position == (1.0, 1.0, 5.5)
    assert p3.obstacles[0].centre == (20.0, 20.0, 10.0)
    assert p3.obstacles[0].half_extents == (2.0, 3.0, 3.0)
    assert p3.sphere_members().tolist() == [False, True, True, True, True]
    p4 = load_scenario("paper-4")
    assert p4.formation.mode == "virtual"
    assert p4.obstacles[0].centre[:2] == (20.0, 6.0)
    assert p4.obstacles[0].half_extents[:2] == (3.0, 2.0)


def test_path_to_a_file_works(tmp_path: Path) -> None:
    text = load_scenario_text("paper-1").replace('name = "paper-1"', 'name = "mine"')
    path = tmp_path / "mine.toml"
    path.write_text(text)
    assert load_scenario(path).name == "mine"
    assert load_scenario(str(path)).name == "mine"


def load_scenario_text(name: str) -> str:
    from importlib import resources

    return resources.files("vehicle_link.mission").joinpath("scenarios", f"{name}.toml").read_text()


def _edit(text: str, old: str, new: str) -> str:
    """Replace the first line that starts with old (comments are never edited)."""
    pattern = re.compile("^" + re.escape(old), re.MULTILINE)
    assert pattern.search(text), old
    return pattern.sub(new.replace("\\", "\\\\"), text, count=1)


BASE = load_scenario_text("paper-3")

# (edit, expected key, expected reason fragment)
BROKEN = [
    (("r_a = 2.0", "r_a = -2.0"), "laws.r_a", "must be a finite number > 0"),
    (("r_a = 2.0", 'r_a = "two"'), "laws.r_a", "expected a number, got string"),
    (("r_a = 2.0", "r_a = true"), "laws.r_a", "expected a number, got boolean"),
    (("k_s = 5.0", "k_s = 5.0\nk_x = 1.0"), "laws.k_x", "unknown key"),
    (("name = ", "colour = 'red'\nname = "), "colour", "unknown key"),
    (("r_d = 1.5", "r_d = 0.0"), "guidance.r_d", "must be a finite number > 0"),
    (("r_d = 1.5", "r_d = nan"), "guidance.r_d", "must be a finite number"),
    (("leader = 0 ", "leader = 7 "), "formation.leader", "only 5 vehicles"),
    (("leader = 0 ", "leader = 1.5 "), "formation.leader", "expected an integer"),
    (('mode = "leader"', 'mode = "swarm"'), "formation.mode", "must be one of"),
    (
        ("half_extents = [2.0, 3.0, 3.0]", "half_extents = [2.0, 0.0, 3.0]"),
        "obstacles[0].half_extents",
        "must be > 0",
    ),
    (
        ("position = [0.5, 1.0, 2.5]", "position = [0.5, 1.0]"),
        "vehicles[1].position",
        "expected an array of 3 numbers, got 2 items",
    ),
    (
        ("position = [0.5, 1.0, 2.5]", "position = [0.5, 1.0, 'up']"),
        "vehicles[1].position[2]",
        "expected a number",
    ),
    (("lat = 47.397742", "lat = 97.0"), "origin.lat", "within [-90, 90]"),
    (("altitude_floor = 2.0", "altitude_floor = 80.0"), "envelope.altitude_floor", "must be below"),
    (
        ("fence_radius = 300.0", "fence_polygon = [[0, 0], [10, 0], [2, 2], [0, 10]]"),
        "envelope.fence_polygon",
        "convex",
    ),
    (("duration = 60.0", "duration = -1.0"), "duration", "must be a finite number > 0"),
    (("[vehicle] ", "[vehicle]\ntime_constant = 0\n"), "vehicle.time_constant", "> 0"),
    (("[vehicle] ", '[vehicle]\nprofile = "x"\n'), "vehicle.profile", "unknown vehicle profile"),
    (("ratio_tol = 1.001", "ratio_tol = 0.9"), "metrics.ratio_tol", ">= 1"),
    (("margin = 0.5", "margin = -0.5"), "avoidance.margin", ">= 0"),
    (("cue = [40.0, 40.0]", "cue = [40.0]"), "tracking.cue", "expected an array of 2"),
    (("q = 0.05", "q = 0.0"), "tracking.q", "> 0"),
]


@pytest.mark.parametrize(("edit", "key", "reason"), BROKEN, ids=[b[1] for b in BROKEN])
def test_broken_file_names_file_key_and_reason(
    tmp_path: Path, edit: tuple[str, str], key: str, reason: str
) -> None:
    path = tmp_path / "broken.toml"
    path.write_text(_edit(BASE, *edit))
    with pytest.raises(FileError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {key}: "), message
    assert reason in message


def test_no_vehicles_is_rejected(tmp_path: Path) -> None:
    text = re.sub(r"\[\[vehicles\]\]\n(name = .*\n)?position = .*\n", "", BASE)
    path = tmp_path / "empty.toml"
    path.write_text(text)
    with pytest.raises(FileError, match=r"empty.toml: vehicles: missing required key"):
        load_scenario(path)
    path.write_text("vehicles = []\n" + text.replace('mode = "leader"', 'mode = "virtual"'))
    with pytest.raises(FileError, match=r"vehicles: .*N >= 1"):
        load_scenario(path)


def test_toml_syntax_error_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("name = \n")
    with pytest.raises(FileError, match=r"bad.toml: TOML syntax error"):
        load_scenario(path)
    with pytest.raises(FileError, match=r"nope.toml: cannot read"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(FileError, match=r"paper-9: .*built-in: paper-1"):
        load_scenario("paper-9")
