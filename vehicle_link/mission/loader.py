"""Scenario files: TOML in, validated `Scenario` out. The only module that reads them.

Every problem is reported as one `FileError` line "FILE: KEY: reason", KEY dotted
(`guidance.r_d`, `vehicles[2].position`). Unknown keys, wrong types and impossible values
are all rejected; nothing is silently defaulted except keys that are absent.
"""

from __future__ import annotations

import re
import tomllib
import typing
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

from vehicle_link.errors import FileError
from vehicle_link.mission.profiles import with_profile
from vehicle_link.mission.schema import Scenario
from vehicle_link.mission.toml_writer import toml_value
from vehicle_link.records import RecordError, build_record

BUILTIN_PACKAGE = "vehicle_link.mission"
BUILTIN_DIR = "scenarios"


def parse_scenario(text: str, source: str) -> Scenario:
    """Parse scenario TOML text; source names the file in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FileError(f"{source}: TOML syntax error: {exc}") from None
    if isinstance(data.get("vehicle"), dict):
        data["vehicle"] = with_profile(data["vehicle"])
    try:
        return typing.cast(Scenario, build_record(Scenario, data))
    except RecordError as exc:
        raise FileError(f"{source}: {exc.key}: {exc.reason}") from None


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package, sorted."""
    folder = resources.files(BUILTIN_PACKAGE).joinpath(BUILTIN_DIR)
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def scenario_source(spec: str | Path) -> tuple[str, str]:
    """The TOML text of a built-in scenario (by name) or of a scenario file (by path), and
    the source name used in error messages."""
    path = Path(spec)
    if path.suffix == ".toml" or path.exists():
        try:
            return path.read_text(encoding="utf-8"), str(path)
        except OSError as exc:
            raise FileError(f"{path}: cannot read: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise FileError(f"{path}: not UTF-8 text") from None
    name = str(spec)
    if name not in builtin_names():
        raise FileError(
            f"{name}: no such scenario file, and not a built-in scenario "
            f"(built-in: {', '.join(builtin_names())})"
        )
    resource = resources.files(BUILTIN_PACKAGE).joinpath(BUILTIN_DIR, f"{name}.toml")
    return resource.read_text(encoding="utf-8"), f"{name}.toml"


def load_scenario(spec: str | Path) -> Scenario:
    """Load a built-in scenario by name (`paper-1`) or any TOML file by path."""
    return parse_scenario(*scenario_source(spec))


def with_defaults(text: str, defaults: Mapping[str, Mapping[str, object]]) -> str:
    """A mission file's text with each key of `defaults` ({table: {key: value}}) that the
    file does not set added under its table's header (the table appended if the file has
    none): how a run on a known vehicle (e.g. SITL) states that vehicle's response and
    tolerances in its flight folder's copy, which replay and plot read back."""
    data = tomllib.loads(text)
    for table, values in defaults.items():
        missing = {k: v for k, v in values.items() if k not in data.get(table, {})}
        if not missing:
            continue
        lines = "\n".join(f"{key} = {toml_value(value)}" for key, value in missing.items())
        found = re.search(rf"^\[{re.escape(table)}\]\s*(#.*)?$", text, re.M)
        if found is None:
            text = f"{text.rstrip()}\n\n[{table}]\n{lines}\n"
        else:
            text = f"{text[: found.end()]}\n{lines}{text[found.end() :]}"
    return text
