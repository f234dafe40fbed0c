"""Scenario files: TOML in, validated `Scenario` out. The only module that reads them.

Every problem is reported as one `ScenarioError` line "FILE: KEY: reason", KEY dotted
(`guidance.r_d`, `vehicles[2].position`). Unknown keys, wrong types and impossible values
are all rejected; nothing is silently defaulted except keys that are absent.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from vehicle_link.mission.schema import Scenario

BUILTIN_PACKAGE = "vehicle_link.mission"
BUILTIN_DIR = "scenarios"


class ScenarioError(Exception):
    """A scenario file that cannot be used; str() is the one-line report."""


class _KeyError(Exception):
    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: {reason}")
        self.key, self.reason = key, reason


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix and not key.startswith("[") else f"{prefix}{key}"


def _type_name(value: object) -> str:
    return {
        bool: "boolean",
        int: "integer",
        float: "number",
        str: "string",
        list: "array",
        dict: "table",
    }.get(type(value), type(value).__name__)


def _number(value: object, key: str, kind: type) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _KeyError(
            key,
            f"expected a {'integer' if kind is int else 'number'}, "
            f"got {_type_name(value)} {value!r}",
        )
    if kind is int:
        if not isinstance(value, int):
            raise _KeyError(key, f"expected an integer, got {value!r}")
        return value
    if not np.isfinite(value):
        raise _KeyError(key, f"must be a finite number, got {value!r}")
    return float(value)


def _convert(tp: Any, value: object, key: str) -> object:
    """Check and convert one TOML value to the annotated field type tp."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        return _convert(options[0], value, key)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise _KeyError(key, f"expected a table, got {_type_name(value)}")
        return _build(typing.cast(type, tp), value, key)
    if tp in (float, int):
        return _number(value, key, tp)
    if tp is str:
        if not isinstance(value, str):
            raise _KeyError(key, f"expected a string, got {_type_name(value)} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise _KeyError(key, f"expected true or false, got {_type_name(value)} {value!r}")
        return value
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        if not isinstance(value, list):
            raise _KeyError(key, f"expected an array of tables, got {_type_name(value)}")
        return tuple(_convert(args[0], item, f"{key}[{i}]") for i, item in enumerate(value))
    if origin is tuple:
        if not isinstance(value, list) or len(value) != len(args):
            got = f"{len(value)} items" if isinstance(value, list) else _type_name(value)
            raise _KeyError(key, f"expected an array of {len(args)} numbers, got {got}")
        return tuple(_number(v, f"{key}[{i}]", float) for i, v in enumerate(value))
    if origin is np.ndarray or tp is np.ndarray:
        if not isinstance(value, list) or not all(
            isinstance(row, list) and len(row) == 2 for row in value
        ):
            raise _KeyError(key, "expected an array of [x, y] pairs")
        rows = [[_number(v, f"{key}[{i}]", float) for v in row] for i, row in enumerate(value)]
        return np.array(rows, dtype=float)
    raise TypeError(f"schema field {key} has an unsupported type {tp!r}")  # pragma: no cover


def _field_key(cls: type, message: str, prefix: str) -> tuple[str, str]:
    """Split a validator message "field: reason" into the dotted key and the reason."""
    names = {f.name: f for f in dataclasses.fields(cls)}
    head, sep, rest = message.partition(": ")
    if not sep or head not in names:
        return prefix or "(top level)", message
    key = _join(prefix, head)
    hints = typing.get_type_hints(cls)
    sub = hints.get(head)
    if sub is not None and dataclasses.is_dataclass(sub):
        return _field_key(typing.cast(type, sub), rest, key)
    return key, rest


def _build(cls: type, table: Mapping[str, object], prefix: str) -> object:
    """Build dataclass cls from a TOML table, rejecting unknown keys."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init and not f.name.startswith("_")}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise _KeyError(
            _join(prefix, unknown[0]),
            f"unknown key (expected one of: {', '.join(sorted(fields))})",
        )
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, object] = {}
    for name, f in fields.items():
        if name in table:
            kwargs[name] = _convert(hints[name], table[name], _join(prefix, name))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise _KeyError(_join(prefix, name), "missing required key")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise _KeyError(*_field_key(cls, str(exc), prefix)) from None


def parse_scenario(text: str, source: str) -> Scenario:
    """Parse scenario TOML text; source names the file in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: TOML syntax error: {exc}") from None
    try:
        return typing.cast(Scenario, _build(Scenario, data, ""))
    except _KeyError as exc:
        raise ScenarioError(f"{source}: {exc.key}: {exc.reason}") from None


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package, sorted."""
    folder = resources.files(BUILTIN_PACKAGE).joinpath(BUILTIN_DIR)
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def load_scenario(spec: str | Path) -> Scenario:
    """Load a built-in scenario by name (`paper-1`) or any TOML file by path."""
    path = Path(spec)
    if path.suffix == ".toml" or path.exists():
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise ScenarioError(f"{path}: not UTF-8 text") from None
        return parse_scenario(text, str(path))
    name = str(spec)
    if name not in builtin_names():
        raise ScenarioError(
            f"{name}: no such scenario file, and not a built-in scenario "
            f"(built-in: {', '.join(builtin_names())})"
        )
    resource = resources.files(BUILTIN_PACKAGE).joinpath(BUILTIN_DIR, f"{name}.toml")
    return parse_scenario(resource.read_text(encoding="utf-8"), f"{name}.toml")
