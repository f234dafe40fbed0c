"""Typed records from plain data: TOML tables and decoded bus payloads become frozen,
validated dataclasses, and every problem is named by its dotted key.

Field annotations drive the checks: float (finite, not bool), int, str, bool, fixed tuples
of numbers (vectors), tuple[X, ...] (arrays), nested dataclasses (tables), `X | None`
(absent or nil), numpy arrays of (x, y) pairs. Each dataclass's own __post_init__ then
checks ranges, raising ValueError("field: reason"), which is mapped to the dotted key.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Mapping
from typing import Any

import numpy as np


class RecordError(Exception):
    """A value that does not fit its record field; key is dotted, reason one phrase."""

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
        raise RecordError(
            key,
            f"expected a {'integer' if kind is int else 'number'}, "
            f"got {_type_name(value)} {value!r}",
        )
    if kind is int:
        if not isinstance(value, int):
            raise RecordError(key, f"expected an integer, got {value!r}")
        return value
    if not np.isfinite(value):
        raise RecordError(key, f"must be a finite number, got {value!r}")
    return float(value)


def _convert(tp: Any, value: object, key: str, strict: bool) -> object:
    """Check and convert one plain value to the annotated field type tp."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        return _convert(options[0], value, key, strict)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise RecordError(key, f"expected a table, got {_type_name(value)}")
        return build_record(typing.cast(type, tp), value, key, strict=strict)
    if tp in (float, int):
        return _number(value, key, tp)
    if tp is str:
        if not isinstance(value, str):
            raise RecordError(key, f"expected a string, got {_type_name(value)} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise RecordError(key, f"expected true or false, got {_type_name(value)} {value!r}")
        return value
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        if not isinstance(value, list):
            raise RecordError(key, f"expected an array, got {_type_name(value)}")
        return tuple(_convert(args[0], item, f"{key}[{i}]", strict) for i, item in enumerate(value))
    if origin is tuple:
        if not isinstance(value, list) or len(value) != len(args):
            got = f"{len(value)} items" if isinstance(value, list) else _type_name(value)
            raise RecordError(key, f"expected an array of {len(args)} numbers, got {got}")
        return tuple(_number(v, f"{key}[{i}]", float) for i, v in enumerate(value))
    if origin is np.ndarray or tp is np.ndarray:
        if not isinstance(value, list) or not all(
            isinstance(row, list) and len(row) == 2 for row in value
        ):
            raise RecordError(key, "expected an array of [x, y] pairs")
        rows = [[_number(v, f"{key}[{i}]", float) for v in row] for i, row in enumerate(value)]
        return np.array(rows, dtype=float)
    raise TypeError(f"schema field {key} has an unsupported type {tp!r}")  # pragma: no cover


@functools.cache
def _schema(cls: type) -> tuple[dict[str, dataclasses.Field[Any]], dict[str, Any]]:
    """The settable fields of dataclass cls and their resolved annotations (cached)."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init and not f.name.startswith("_")}
    return fields, typing.get_type_hints(cls)


def _field_key(cls: type, message: str, prefix: str) -> tuple[str, str]:
    """Split a validator message "field: reason" into the dotted key and the reason."""
    fields, hints = _schema(cls)
    head, sep, rest = message.partition(": ")
    if not sep or head not in fields:
        return prefix or "(top level)", message
    key = _join(prefix, head)
    sub = hints.get(head)
    if sub is not None and dataclasses.is_dataclass(sub):
        return _field_key(typing.cast(type, sub), rest, key)
    return key, rest


def build_record(
    cls: type, table: Mapping[str, object], prefix: str = "", *, strict: bool = True
) -> object:
    """Build the frozen dataclass cls from a plain mapping (TOML table, decoded msgpack map).

    Values are checked against the field annotations; the dataclass's own validation then
    runs. strict: unknown keys are an error (else they are ignored, for additive fields).
    Raises RecordError naming the dotted key."""
    fields, hints = _schema(cls)
    unknown = sorted(set(table) - set(fields))
    if unknown and strict:
        raise RecordError(
            _join(prefix, unknown[0]),
            f"unknown key (expected one of: {', '.join(sorted(fields))})",
        )
    kwargs: dict[str, object] = {}
    for name, f in fields.items():
        if name in table:
            kwargs[name] = _convert(hints[name], table[name], _join(prefix, name), strict)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise RecordError(_join(prefix, name), "missing required key")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise RecordError(*_field_key(cls, str(exc), prefix)) from None
