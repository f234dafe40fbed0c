"""The mission file reference (docs/mission-reference.md) is the generator's output, and
the generator covers every key the loader accepts."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import tomllib
import typing
from pathlib import Path

from vehicle_link.mission import reference
from vehicle_link.mission.loader import builtin_names, scenario_source
from vehicle_link.mission.schema import Scenario

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "mission-reference.md"


def test_committed_page_equals_the_generator_output() -> None:
    assert PAGE.read_text(encoding="utf-8") == reference.markdown(), (
        "docs/mission-reference.md is stale: regenerate it with "
        "`python -m vehicle_link.mission.reference > docs/mission-reference.md`"
    )


def test_module_prints_the_page() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "vehicle_link.mission.reference"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
        timeout=60,
    ).stdout
    assert out == reference.markdown()


def _schema_keys(cls: type, prefix: str = "") -> set[str]:
    """Every dotted key a file may set (tables as their own key too)."""
    out: set[str] = set()
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init or f.name.startswith("_"):
            continue
        key = f"{prefix}{f.name}"
        out.add(key)
        tp = hints[f.name]
        args = typing.get_args(tp)
        if dataclasses.is_dataclass(tp):
            out |= _schema_keys(typing.cast(type, tp), key + ".")
        elif args and args[-1] is Ellipsis and dataclasses.is_dataclass(args[0]):
            out |= _schema_keys(typing.cast(type, args[0]), key + ".")
    return out


def _page_keys() -> set[str]:
    out: set[str] = set()
    for table in reference.tables():
        prefix = "" if table.header == "top level" else table.header.strip("[]") + "."
        if prefix:
            out.add(prefix.rstrip("."))
        out |= {prefix + k.name for k in table.keys}
    return out


def test_every_schema_key_is_on_the_page_and_nothing_else() -> None:
    assert _page_keys() == _schema_keys(Scenario)


def test_every_key_has_a_description_type_and_default() -> None:
    for table in reference.tables():
        assert table.doc, table.header
        for key in table.keys:
            assert key.description, f"{table.header} {key.name}"
            assert key.type and key.default, f"{table.header} {key.name}"


def test_notes_name_real_keys_and_are_used() -> None:
    used = {(t.cls, k.name): k.description for t in reference.tables() for k in t.keys}
    for (cls, name), note in reference.NOTES.items():
        assert used.get((cls, name)) == note, f"note for {cls}.{name} unused or stale"


def test_builtin_files_use_only_keys_on_the_page() -> None:
    keys = _page_keys()

    def walk(table: dict[str, object], prefix: str) -> None:
        for name, value in table.items():
            key = prefix + name
            assert key in keys, key
            items = value if isinstance(value, list) else [value]
            for item in items:
                if isinstance(item, dict):
                    walk(item, key + ".")

    for name in builtin_names():
        walk(tomllib.loads(scenario_source(name)[0]), "")


def test_types_and_defaults_read_as_toml() -> None:
    rows = {(t.header, k.name): k for t in reference.tables() for k in t.keys}
    assert rows[("[laws]", "r_a")].default == "required"
    assert rows[("[laws]", "r_cut")].type == "number, optional"
    assert rows[("[formation]", "setpoint_rate")].default == "20.0"
    assert rows[("[formation.on_target_lost]", "behaviour")].default == '"hold"'
    assert rows[("[[targets]]", "loop")].default == "false"
    assert rows[("[[targets]]", "waypoints")].type == "array of [x, y]"
    assert rows[("[envelope]", "fence_polygon")].type == "array of [x, y], optional"
    assert rows[("[tracking]", "cue")].type == "[x, y], optional"
    assert rows[("[[vehicles]]", "position")].type == "[x, y, z]"


def test_required_tables_are_marked() -> None:
    required = {t.header for t in reference.tables() if t.required}
    assert required == {
        "[origin]",
        "[laws]",
        "[guidance]",
        "[envelope]",
        "[[vehicles]]",
        "[[targets]]",
    }
