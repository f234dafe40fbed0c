"""Typed records from plain data: TOML tables and decoded bus payloads become frozen,
validated dataclasses, and every problem is named by its dotted key.

Field annotations drive the checks: float (finite, not bool), int, str, bool, fixed tuples
of numbers (vectors), tuple[X, ...] (arrays), nested dataclasses (tables), `X | None`
(absent or nil), numpy arrays of (x, y) pairs. Each dataclass's own __post_init__ then
checks ranges, raising ValueError("field: reason"), which is mapped to the dotted key.

The checks are compiled once per record type (`RecordReader`): one converter per field,
chosen from its annotation, whose fast path accepts a well-typed value at the cost of a
type test; every reason for a rejection is worded by the full checks behind it. A frozen
dataclass of plain fields is made without its __init__ (its values stored, then its
__post_init__ run: all that __init__ does), so a record must not write an __init__ of
its own.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

#: Checks one plain value against a field type and returns it converted; raises RecordError
#: with the key relative to the value ("" for the value itself, "[2]" for its third item).
Converter = Callable[[object], object]


class RecordError(Exception):
    """A value that does not fit its record field; key is dotted, reason one phrase."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: {reason}")
        self.key, self.reason = key, reason


def _join(prefix: str, key: str) -> str:
    if not prefix or not key:
        return prefix + key
    return f"{prefix}{key}" if key.startswith("[") else f"{prefix}.{key}"


def _type_name(value: object) -> str:
    return {
        bool: "boolean",
        int: "integer",
        float: "number",
        str: "string",
        list: "array",
        dict: "table",
    }.get(type(value), type(value).__name__)


def _number(value: object, kind: type) -> float | int:
    """The full check of one number (int or float kind); floats come back as float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        expected = "an integer" if kind is int else "a number"
        raise RecordError("", f"expected {expected}, got {_type_name(value)} {value!r}")
    if kind is int:
        if not isinstance(value, int):
            raise RecordError("", f"expected an integer, got {value!r}")
        return value
    try:
        number = float(value)
    except OverflowError:  # an integer beyond the float range
        number = math.inf
    if not math.isfinite(number):
        raise RecordError("", f"must be a finite number, got {value!r}")
    return number


def _float(value: object) -> object:
    if type(value) is float and math.isfinite(value):
        return value
    return _number(value, float)


def _int(value: object) -> object:
    return value if type(value) is int else _number(value, int)


def _str(value: object) -> object:
    if isinstance(value, str):
        return value
    raise RecordError("", f"expected a string, got {_type_name(value)} {value!r}")


def _bool(value: object) -> object:
    if value is True or value is False:
        return value
    raise RecordError("", f"expected true or false, got {_type_name(value)} {value!r}")


def _items(convert: Converter, values: Sequence[object]) -> tuple[object, ...]:
    """Each of values converted; an error names the item by its index."""
    out = []
    for i, value in enumerate(values):
        try:
            out.append(convert(value))
        except RecordError as exc:
            raise RecordError(_join(f"[{i}]", exc.key), exc.reason) from None
    return tuple(out)


def _vector(size: int) -> Converter:
    """A fixed tuple of `size` finite numbers (as floats)."""

    def convert(value: object) -> object:
        if not isinstance(value, list) or len(value) != size:
            got = f"{len(value)} items" if isinstance(value, list) else _type_name(value)
            raise RecordError("", f"expected an array of {size} numbers, got {got}")
        for item in value:  # the common case: finite floats already
            if type(item) is not float or not math.isfinite(item):
                return _items(_float, value)
        return tuple(value)

    return convert


def _fixed(converters: tuple[Converter, ...]) -> Converter:
    """A fixed tuple of items of their own types (tuple[int, int]: two integers)."""

    def convert(value: object) -> object:
        if not isinstance(value, list) or len(value) != len(converters):
            got = f"{len(value)} items" if isinstance(value, list) else _type_name(value)
            raise RecordError("", f"expected an array of {len(converters)} items, got {got}")
        out = []
        for i, (convert_item, item) in enumerate(zip(converters, value, strict=True)):
            try:
                out.append(convert_item(item))
            except RecordError as exc:
                raise RecordError(_join(f"[{i}]", exc.key), exc.reason) from None
        return tuple(out)

    return convert


def _array(item_type: Any, convert_item: Converter) -> Converter:
    """tuple[X, ...]: any number of items, each checked as X."""
    exact = item_type if item_type in _TYPE_IS_ENOUGH else None

    def convert(value: object) -> object:
        if not isinstance(value, list):
            raise RecordError("", f"expected an array, got {_type_name(value)}")
        if exact is not None and all(type(item) is exact for item in value):
            return tuple(value)
        return _items(convert_item, value)

    return convert


def _optional(convert_value: Converter) -> Converter:
    def convert(value: object) -> object:
        return None if value is None else convert_value(value)

    return convert


def _table(reader: RecordReader) -> Converter:
    """A nested dataclass, from a table."""

    def convert(value: object) -> object:
        if not isinstance(value, dict):
            raise RecordError("", f"expected a table, got {_type_name(value)}")
        return reader.read(value)

    return convert


def _pair(row: object) -> object:
    x, y = typing.cast(Sequence[object], row)
    return (_float(x), _float(y))


def _pairs(value: object) -> object:
    """A numpy array of (x, y) rows; an error names the row."""
    if not isinstance(value, list) or not all(
        isinstance(row, list) and len(row) == 2 for row in value
    ):
        raise RecordError("", "expected an array of [x, y] pairs")
    return np.array(_items(_pair, value), dtype=float)


_SCALARS: dict[object, Converter] = {float: _float, int: _int, str: _str, bool: _bool}
#: Field types whose values need no check beyond their type (a float must also be finite).
_TYPE_IS_ENOUGH = frozenset({int, str, bool})


def _converter(tp: Any, strict: bool) -> Converter:
    """The converter for the field annotation tp."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        first = _converter(next(a for a in args if a is not type(None)), strict)
        return _optional(first) if type(None) in args else first
    if dataclasses.is_dataclass(tp):
        return _table(_reader(typing.cast(type, tp), strict))
    if tp in _SCALARS:
        return _SCALARS[tp]
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return _array(args[0], _converter(args[0], strict))
    if origin is tuple and all(a is float for a in args):
        return _vector(len(args))
    if origin is tuple:
        return _fixed(tuple(_converter(a, strict) for a in args))
    if origin is np.ndarray or tp is np.ndarray:
        return _pairs
    raise TypeError(f"unsupported record field type {tp!r}")


def _fills_directly(cls: type) -> bool:
    """Whether an instance of cls may be made by storing its field values and calling its
    __post_init__, which is all the generated __init__ of a frozen dataclass does when every
    field is a public init field (no InitVar, no init=False field, no __slots__)."""
    fields = dataclasses.fields(cls)
    parameters = list(inspect.signature(cls).parameters)
    return (
        cls.__dataclass_params__.frozen  # type: ignore[attr-defined]
        and not hasattr(cls, "__slots__")
        and all(f.init and not f.name.startswith("_") for f in fields)
        and parameters == [f.name for f in fields]
    )


_ABSENT: Any = object()


class RecordReader:
    """Reads one dataclass from plain mappings, with its field checks compiled once
    (`_reader` caches one per type). strict: unknown keys are an error (else they
    are ignored, for additive fields)."""

    def __init__(self, cls: type, strict: bool) -> None:
        hints = typing.get_type_hints(cls)
        settable = [f for f in dataclasses.fields(cls) if f.init and not f.name.startswith("_")]
        self.cls, self.strict, self.hints = cls, strict, hints
        self.names = frozenset(f.name for f in settable)
        self.defaults = {f.name: f for f in settable}
        #: (name, exact type or None, converter): a value of the field's exact type (int,
        #: str, bool) is valid as it is; any other value goes through the converter.
        self.fields = tuple(
            (
                f.name,
                hints[f.name] if hints[f.name] in _TYPE_IS_ENOUGH else None,
                _converter(hints[f.name], strict),
            )
            for f in settable
        )
        self.direct = _fills_directly(cls)
        self.post_init: Callable[[object], None] | None = getattr(cls, "__post_init__", None)

    def read(self, table: Mapping[str, object]) -> object:
        """The record held by table; RecordError keys are relative to it ("" for the record)."""
        if self.strict and not self.names.issuperset(table):
            unknown = sorted(set(table) - self.names)
            expected = ", ".join(sorted(self.names))
            raise RecordError(unknown[0], f"unknown key (expected one of: {expected})")
        values: dict[str, object] = {}
        try:
            for name, exact, convert in self.fields:
                value = table.get(name, _ABSENT)
                if type(value) is not exact:
                    value = self._default(name) if value is _ABSENT else convert(value)
                values[name] = value
        except RecordError as exc:
            raise RecordError(_join(name, exc.key), exc.reason) from None
        try:
            return self._make(values)
        except ValueError as exc:
            raise RecordError(*self._split(str(exc))) from None

    def _default(self, name: str) -> object:
        f = self.defaults[name]
        if f.default is not dataclasses.MISSING:
            return f.default
        if f.default_factory is not dataclasses.MISSING:
            return f.default_factory()
        raise RecordError("", "missing required key")

    def _make(self, values: dict[str, object]) -> object:
        if not self.direct:
            return self.cls(**values)
        record: object = object.__new__(self.cls)
        record.__dict__.update(values)
        if self.post_init is not None:
            self.post_init(record)
        return record

    def _split(self, message: str) -> tuple[str, str]:
        """A validator message "field: reason" as the relative key and the reason."""
        head, sep, rest = message.partition(": ")
        if not sep or head not in self.names:
            return "", message
        sub = self.hints[head]
        if dataclasses.is_dataclass(sub):
            key, reason = _reader(typing.cast(type, sub), self.strict)._split(rest)
            return _join(head, key), reason
        return head, rest


@functools.cache
def _reader(cls: type, strict: bool) -> RecordReader:
    """The (cached) reader of dataclass cls."""
    return RecordReader(cls, strict)


def build_record(
    cls: type, table: Mapping[str, object], prefix: str = "", *, strict: bool = True
) -> object:
    """Build the frozen dataclass cls from a plain mapping (TOML table, decoded msgpack map).

    Values are checked against the field annotations; the dataclass's own validation then
    runs. strict: unknown keys are an error (else they are ignored, for additive fields).
    Raises RecordError naming the dotted key (prefix: the key of the table itself)."""
    try:
        return _reader(cls, strict).read(table)
    except RecordError as exc:
        raise RecordError(_join(prefix, exc.key) or "(top level)", exc.reason) from None
