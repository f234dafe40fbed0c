"""The compiled bus decoder against a plain reference: the schema's rules written out field
by field, here only. For random and corrupted payloads both accept or both reject; the
decoder's reason names one of the problems the reference finds, and what it accepts equals,
type for type, the message the reference builds."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.bus.test_schema import COMMAND, STATE
from tests.strategies import SETTINGS
from vehicle_link.bus.schema import (
    MAX_ACCEL,
    MAX_COORD,
    MAX_ID,
    MAX_PAYLOAD,
    MAX_SPEED,
    SCHEMA_VERSION,
    STATUSES,
    BusDecodeError,
    FormationCommand,
    Message,
    VehicleState,
    decode,
    encode,
)

Check = Callable[[Any], bool]
Make = Callable[[Any], Any]
REQUIRED = object()


def number(x: Any) -> bool:
    return type(x) in (int, float) and math.isfinite(x)


def integer(x: Any) -> bool:
    return type(x) is int


def within(low: float, high: float, *, open_low: bool = False) -> Check:
    return lambda x: number(x) and (low < x if open_low else low <= x) and x <= high


def optional(check: Check) -> Check:
    return lambda x: x is None or check(x)


def vector(size: int, limit: float) -> Check:
    return lambda x: (
        isinstance(x, list)
        and len(x) == size
        and all(number(v) for v in x)
        and math.hypot(*x) <= limit
    )


def vehicle_id(x: Any) -> bool:
    return integer(x) and 1 <= x <= MAX_ID


def count(x: Any) -> bool:
    return integer(x) and 0 <= x < 2**63


def box(x: Any) -> bool:
    return (
        isinstance(x, list)
        and len(x) == 6
        and all(number(v) and abs(v) <= MAX_COORD for v in x)
        and min(x[3:]) > 0
    )


def members(x: Any) -> bool:
    return isinstance(x, list) and all(vehicle_id(m) for m in x) and len(set(x)) == len(x)


def same(x: Any) -> Any:
    return x


def floats(x: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in x)


def maybe_float(x: Any) -> float | None:
    return None if x is None else float(x)


def text(x: Any) -> bool:
    return isinstance(x, str)


#: field: (default or REQUIRED, check of the value as unpacked, the record's value of it).
Rules = dict[str, tuple[object, Check, Make]]
STATE_RULES: Rules = {
    "id": (REQUIRED, vehicle_id, same),
    "t": (REQUIRED, within(0.0, math.inf), float),
    "seq": (REQUIRED, count, same),
    "p": (REQUIRED, vector(3, MAX_COORD), floats),
    "v": (REQUIRED, vector(3, MAX_SPEED), floats),
    "autopilot": (REQUIRED, text, same),
    "mode": (REQUIRED, text, same),
    "armed": (REQUIRED, lambda x: isinstance(x, bool), same),
    "status": (REQUIRED, lambda x: x in STATUSES, same),
    "battery": (None, optional(within(0.0, 1.0)), maybe_float),
    "missed": (0, count, same),
    "mavlink_lost": (0, count, same),
    "mavlink_received": (0, count, same),
}
COMMAND_RULES: Rules = {
    "t": (REQUIRED, within(0.0, math.inf), float),
    "seq": (REQUIRED, count, same),
    "centre": (REQUIRED, vector(3, MAX_COORD), floats),
    "v_c": (REQUIRED, vector(3, MAX_SPEED), floats),
    "a_c": (REQUIRED, vector(3, MAX_ACCEL), floats),
    "members": (REQUIRED, members, tuple),
    "r_a": (REQUIRED, within(0.0, 1e4, open_low=True), float),
    "k_s": (REQUIRED, within(0.0, 1e4, open_low=True), float),
    "k_r": (REQUIRED, within(0.0, 1e4), float),
    "saturation": (REQUIRED, within(0.0, 1e4, open_low=True), float),
    "leader": (None, optional(vehicle_id), same),
    "obstacles": (
        (),
        lambda x: isinstance(x, list) and all(map(box, x)),
        lambda x: tuple(map(floats, x)),
    ),
    "radial_scale": (1.0, within(0.0, 1.0, open_low=True), float),
    "r_cut": (None, optional(within(0.0, MAX_COORD, open_low=True)), maybe_float),
}
Kind = type[VehicleState] | type[FormationCommand]
RULES: dict[Kind, Rules] = {VehicleState: STATE_RULES, FormationCommand: COMMAND_RULES}


@dataclass(frozen=True)
class Verdict:
    message: Message | None  # accepted: the message it holds
    problems: frozenset[str]  # rejected: the reasons (top level) or fields, any one will do


def reference(payload: bytes, kind: Kind) -> Verdict:
    """What the schema's rules make of a payload, checked one rule at a time."""

    def bad(*problems: str) -> Verdict:
        return Verdict(None, frozenset(problems))

    if len(payload) > MAX_PAYLOAD:
        return bad("too large")
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception:
        return bad("not msgpack")
    if not isinstance(data, dict):
        return bad("not a map")
    version = data.get("_schema")
    if type(version) is not int or version != SCHEMA_VERSION:  # neither true nor 1.0
        return bad("wrong version")
    if data.get("_type") != kind.TYPE:
        return bad("wrong type")
    values: dict[str, Any] = {}
    problems: set[str] = set()
    for name, (default, check, make) in RULES[kind].items():
        if name not in data:
            values[name] = default
            if default is REQUIRED:
                problems.add(name)
        elif check(data[name]):
            values[name] = make(data[name])
        else:
            problems.add(name)
    return bad(*problems) if problems else Verdict(kind(**values), frozenset())


def _shape(x: Any) -> Any:
    """The types of a value, item by item."""
    return tuple(_shape(v) for v in x) if isinstance(x, tuple) else type(x)


def _agree(payload: bytes, kind: Kind) -> None:
    expected = reference(payload, kind)
    try:
        got = decode(payload, kind)  # type: ignore[type-var]
    except BusDecodeError as exc:
        reason = str(exc)
        head = re.split(r"[\[.]|: ", reason)[0] if ": " in reason else reason
        assert head in expected.problems, (reason, expected)
        return
    assert expected.message is not None, (got, expected)
    assert got == expected.message
    assert {k: _shape(v) for k, v in vars(got).items()} == {
        k: _shape(v) for k, v in vars(expected.message).items()
    }


#: The schema's limits: values are probed at, just inside and just beyond them.
LIMITS = (0.0, 1.0, 1e3, 1e4, MAX_ID, MAX_COORD, MAX_SPEED, MAX_ACCEL, 2.0**63)
AT_LIMITS = [
    x
    for limit in LIMITS
    for near in (limit, math.nextafter(limit, math.inf), math.nextafter(limit, -math.inf))
    for x in (near, -near)
] + [n for limit in LIMITS for n in (int(limit) - 1, int(limit), int(limit) + 1)]
ODD: list[Any] = [
    math.nan,
    math.inf,
    -math.inf,
    True,
    False,
    None,
    "",
    "1",
    "dancing",
    b"1",
    {},
    [],
]


def _variants(value: Any) -> list[Any]:
    """Values in the place of a valid one that probe each rule: numbers at the limits,
    non-finite ones, other kinds; for an array also each item replaced so, one dropped,
    one added, and its magnitude at each limit."""
    out = [*AT_LIMITS, *ODD, *STATUSES, [value]]
    if isinstance(value, list) and value:
        for i, item in enumerate(value):
            out += [[*value[:i], x, *value[i + 1 :]] for x in _variants(item)]
        out += [value[1:], [*value, 0.0], *([x] + [0.0] * (len(value) - 1) for x in AT_LIMITS)]
    return out


SCALARS = st.none() | st.booleans() | st.floats() | st.integers(-(2**63), 2**64 - 1)
VALUES = st.recursive(
    SCALARS | st.text(max_size=4) | st.binary(max_size=4),
    lambda inner: st.lists(inner, max_size=7) | st.dictionaries(st.text(max_size=3), inner),
    max_leaves=8,
)
#: More examples than the default: most corrupted fields are refused on their type alone.
MANY = settings(SETTINGS, max_examples=300)


def _table(message: Message) -> dict[str, Any]:
    return msgpack.unpackb(encode(message), raw=False)  # type: ignore[no-any-return]


DELETE = object()


def _payload(table: dict[str, Any], changes: dict[str, Any]) -> bytes:
    """The payload of table with changes (a change to DELETE drops the key)."""
    edited = {**table, **changes}
    return bytes(msgpack.packb({k: v for k, v in edited.items() if v is not DELETE}))


RESERVED = {"_schema": [2, "1", True, 1.0, None, DELETE], "_type": ["status", 1, None, DELETE]}


def _sweep(base: Message) -> list[bytes]:
    """base's payload with each field, in turn, deleted or replaced by each of its variants,
    and with each reserved key wrong."""
    table = _table(base)
    changes = [{name: DELETE} for name in table] + [
        {name: x} for name, value in table.items() for x in _variants(value)
    ]
    changes += [{key: x} for key, wrong in RESERVED.items() for x in wrong]
    return [_payload(table, change) for change in [*changes, {"extra": 1, "_extra": 2}]]


def _edited(base: Message) -> st.SearchStrategy[bytes]:
    """base's payload with a few fields replaced by variants or random values, or deleted."""
    table = _table(base)

    def change(name: str) -> st.SearchStrategy[dict[str, Any]]:
        value = st.sampled_from([DELETE, *_variants(table[name])]) | VALUES
        return value.map(lambda x: {name: x})

    edits = st.lists(st.sampled_from(list(table)).flatmap(change), min_size=1, max_size=3)
    return edits.map(lambda dicts: _payload(table, {k: v for d in dicts for k, v in d.items()}))


def _corrupted(base: Message) -> st.SearchStrategy[bytes]:
    """The payload of base with bytes overwritten, and perhaps cut short or extended."""
    packed = encode(base)
    spots = st.lists(
        st.tuples(st.integers(0, len(packed) - 1), st.integers(0, 255)), min_size=1, max_size=4
    )

    def apply(changes: list[tuple[int, int]], cut: int, tail: bytes) -> bytes:
        out = bytearray(packed)
        for at, byte in changes:
            out[at] = byte
        return bytes(out[: len(out) - cut]) + tail

    return st.builds(apply, spots, st.integers(0, 3), st.binary(max_size=3))


@pytest.mark.parametrize(("kind", "base"), [(VehicleState, STATE), (FormationCommand, COMMAND)])
def test_each_field_at_its_limits_and_of_each_wrong_kind(kind: Kind, base: Message) -> None:
    payloads = _sweep(base)
    accepted = sum(reference(payload, kind).message is not None for payload in payloads)
    assert 0.05 < accepted / len(payloads) < 0.8, accepted  # both verdicts, many times each
    for payload in payloads:
        _agree(payload, kind)


@MANY
@given(_edited(STATE))
def test_state_fields_edited(payload: bytes) -> None:
    _agree(payload, VehicleState)


@MANY
@given(_edited(COMMAND))
def test_command_fields_edited(payload: bytes) -> None:
    _agree(payload, FormationCommand)


@SETTINGS
@given(_corrupted(STATE), _corrupted(COMMAND))
def test_corrupted_bytes(state: bytes, command: bytes) -> None:
    _agree(state, VehicleState)
    _agree(command, FormationCommand)


@SETTINGS
@given(st.dictionaries(st.sampled_from(list(STATE_RULES)), VALUES))
def test_random_state_tables(table: dict[str, Any]) -> None:
    _agree(msgpack.packb({"_schema": SCHEMA_VERSION, "_type": "state", **table}), VehicleState)


def test_the_reference_accepts_the_valid_messages_and_rejects_a_bad_one() -> None:
    """The reference is not vacuous: it takes the valid messages, refuses a changed field."""
    assert reference(encode(STATE), VehicleState).message == STATE
    assert reference(encode(COMMAND), FormationCommand).message == COMMAND
    bad = msgpack.packb({**_table(STATE), "battery": 2.0})
    assert reference(bad, VehicleState).problems == {"battery"}
