"""Derived scenario files: written by the one TOML writer, read back by the loader."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vehicle_link.errors import UsageError
from vehicle_link.mission.derive import derive_scenario
from vehicle_link.mission.loader import load_scenario, scenario_source
from vehicle_link.mission.toml_writer import toml_text, toml_value


def _edit(d: dict[str, Any]) -> None:
    d["laws"]["r_a"] = np.float64(3.5)
    d["vehicles"].append({"position": np.array([0.0, 1.0, 10.2]), "name": 'fifth "5"'})
    d["formation"]["on_target_lost"] = {"behaviour": "search"}


def test_a_derived_paper_1_round_trips_with_its_edit(tmp_path: Path) -> None:
    path, scenario = derive_scenario(tmp_path, "derived", _edit)
    assert path == tmp_path / "derived.toml"
    assert scenario.name == "derived"
    assert scenario.laws.r_a == 3.5
    assert scenario.n_vehicles == load_scenario("paper-1").n_vehicles + 1
    assert scenario.vehicles[-1].position == (0.0, 1.0, 10.2)
    assert scenario.vehicles[-1].name == 'fifth "5"'
    assert scenario.formation.on_target_lost.behaviour == "search"
    expected = tomllib.loads(scenario_source("paper-1")[0])
    expected["name"] = "derived"
    _edit(expected)
    text = path.read_text(encoding="utf-8")
    assert tomllib.loads(text) == tomllib.loads(toml_text(expected))
    assert "\n[[vehicles]]\nposition = [0.0, 1.0, 10.2]\n" in text  # arrays on one line


def test_an_edit_the_schema_rejects_is_the_loaders_one_line(tmp_path: Path) -> None:
    def negative(d: dict[str, Any]) -> None:
        d["laws"]["r_a"] = -1.0

    with pytest.raises(UsageError, match=r"^.*bad\.toml: laws\.r_a: ") as caught:
        derive_scenario(tmp_path, "bad", negative)
    assert "\n" not in str(caught.value)


def test_a_value_toml_cannot_hold_fails_before_writing(tmp_path: Path) -> None:
    def unset(d: dict[str, Any]) -> None:
        d["vehicles"][1]["position"] = [0.0, None, 1.0]

    with pytest.raises(TypeError, match=r"^vehicles\[1\]\.position\[1\]: no TOML form for None"):
        derive_scenario(tmp_path, "unset", unset)
    assert not (tmp_path / "unset.toml").exists()
    with pytest.raises(TypeError, match="no TOML form for"):
        toml_text({"laws": {"r_a": object()}})


def test_one_value_on_one_line() -> None:
    assert toml_value(20.0) == "20.0"
    assert toml_value(np.float32(0.5)) == "0.5"
    assert toml_value(3) == "3"
    assert toml_value(False) == "false"
    assert toml_value('say "hold"') == '"say \\"hold\\""'
    assert toml_value((0.0, 0.0, 0.0)) == "[0.0, 0.0, 0.0]"
    assert toml_value(()) == "[]"
    assert toml_value([[1.0, 2.0], [3.0, 4.0]]) == "[[1.0, 2.0], [3.0, 4.0]]"
    with pytest.raises(TypeError, match="no one-line TOML form"):
        toml_value({"a": 1})
