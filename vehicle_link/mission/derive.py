"""Scenario files derived from another one: its tables parsed, changed, written back as TOML
and read by the loader, as the commands will read them."""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vehicle_link.mission.loader import load_scenario, scenario_source
from vehicle_link.mission.schema import Scenario
from vehicle_link.mission.toml_writer import toml_text


def derive_scenario(
    folder: Path,
    name: str,
    edit: Callable[[dict[str, Any]], None],
    base: str | Path = "paper-1",
) -> tuple[Path, Scenario]:
    """FOLDER/NAME.toml: scenario `base` (a built-in name or a file) renamed NAME and changed
    by `edit` (in place, on its parsed tables), and the Scenario loaded from it.
    FileError (the loader's one line) for an edit the schema rejects; TypeError, before
    anything is written, for a value TOML cannot hold."""
    data = tomllib.loads(scenario_source(base)[0])
    data["name"] = name
    edit(data)
    text = toml_text(data)
    path = folder / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path, load_scenario(path)
