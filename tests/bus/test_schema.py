"""Bus wire schema: every message survives a round trip; every bad payload is one reason."""

from __future__ import annotations

import contextlib
import math
from dataclasses import fields

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.strategies import SETTINGS
from vehicle_link.bus.schema import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    ActionRequest,
    BusDecodeError,
    FormationCommand,
    Message,
    Observation,
    StatusEvent,
    TargetEstimate,
    VehicleState,
    decode,
    encode,
)

STATE = VehicleState(
    id=3,
    t=12.5,
    seq=7,
    p=(1.0, -2.0, 10.0),
    v=(0.5, 0.0, -0.1),
    autopilot="ardupilot",
    mode="GUIDED",
    armed=True,
    status="flying",
    battery=0.8,
)
COMMAND = FormationCommand(
    t=1.0,
    seq=1,
    centre=(0.0, 0.0, 10.0),
    v_c=(1.0, 0.0, 0.0),
    a_c=(0.0, 0.1, 0.0),
    members=(1, 2, 3, 4),
    r_a=2.0,
    k_s=5.0,
    k_r=5.0,
    saturation=3.0,
    leader=None,
    obstacles=((20.0, 6.0, 10.0, 3.0, 2.0, 10.0),),
    r_cut=6.0,
)
EXAMPLES = [
    STATE,
    Observation(observer=2, t=3.0, seq=9, p=(5.0, 5.0), h_acc=0.5),
    Observation(observer=2, t=3.0, seq=9, p=(5.0, 5.0), h_acc=0.5, v=(1.0, 0.0), vel_acc=0.2),
    COMMAND,
    TargetEstimate(
        t=2.0,
        seq=3,
        x=(1.0, 2.0, 0.1, 0.2),
        cov=tuple(float(i == j) for i in range(4) for j in range(4)),
        status="confirmed",
    ),
    StatusEvent(id=1, t=4.0, seq=2, status="holding", detail="no formation command for 1.0 s"),
    ActionRequest(t=5.0, seq=1, action="land", vehicles=(2, 3), origin="gcs"),
    ActionRequest(t=5.0, seq=2, action="arm-takeoff"),
]


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(message: object) -> None:
    assert decode(encode(message), type(message)) == message  # type: ignore[arg-type]


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
def test_wire_map_holds_the_fields_in_order_also_after_a_decode(message: Message) -> None:
    packed = encode(message)
    names = [f.name for f in fields(message)]
    assert list(msgpack.unpackb(packed)) == ["_schema", "_type", *names]
    assert encode(decode(packed, type(message))) == packed  # type: ignore[type-var]


@SETTINGS
@given(
    p=st.tuples(*[st.floats(-1e5, 1e5)] * 3),
    v=st.tuples(*[st.floats(-100, 100)] * 3),
    t=st.floats(0, 1e10),
    seq=st.integers(0, 2**63 - 1),
)
def test_state_round_trip_is_exact(p, v, t, seq) -> None:  # type: ignore[no-untyped-def]
    state = VehicleState(
        id=1, t=t, seq=seq, p=p, v=v, autopilot="px4", mode="OFFBOARD", armed=False, status="ready"
    )
    assert decode(encode(state), VehicleState) == state


def _payload(**changes: object) -> bytes:
    data = {"_schema": SCHEMA_VERSION, "_type": "state", **STATE.__dict__}
    data.update(changes)
    return bytes(msgpack.packb(data))


BAD = [
    (b"", "not msgpack"),
    (b"\xc1garbage", "not msgpack"),
    (encode(STATE)[:-5], "not msgpack"),
    (msgpack.packb([1, 2, 3]), "not a map"),
    (_payload(_schema=2), "wrong version"),
    (_payload(_schema=True), "wrong version"),
    (_payload(_type="observation"), "wrong type"),
    (_payload(id=0), "id: vehicle ids are 1..65535"),
    (_payload(p=[1.0, 2.0]), "p: expected an array of 3 numbers, got 2 items"),
    (_payload(p=[math.nan, 0.0, 0.0]), "p[0]: must be a finite number"),
    (_payload(v=None), "v: expected an array of 3 numbers"),
    (_payload(status="dancing"), "status: unknown status"),
    (_payload(battery=1.5), "battery: must be a fraction"),
    (_payload(missed=-1), "missed: must be a count >= 0"),
    (_payload(armed="yes"), "armed: expected true or false"),
    (_payload(p=[1e7, 0.0, 0.0]), "p: magnitude over"),
    (_payload(seq=-1), "seq: out of range"),
    (b"\x00" * 70000, "too large"),
]


@pytest.mark.parametrize(("payload", "reason"), BAD, ids=[r for _, r in BAD])
def test_bad_payload_is_dropped_with_a_reason(payload: bytes, reason: str) -> None:
    with pytest.raises(BusDecodeError) as info:
        decode(payload, VehicleState)
    assert str(info.value).startswith(reason), str(info.value)


def test_missing_field_is_named() -> None:
    data = {"_schema": SCHEMA_VERSION, "_type": "state", **STATE.__dict__}
    del data["mode"]
    with pytest.raises(BusDecodeError, match=r"^mode: missing required key"):
        decode(msgpack.packb(data), VehicleState)


def test_a_pair_of_integers_takes_integers_only() -> None:
    """TargetEstimate.fused_up_to, (observer, seq): each item an integer, kept as one."""
    data = {"_schema": SCHEMA_VERSION, "_type": "target-estimate", "t": 1.0, "seq": 1}
    data |= {"x": [0.0, 0.0, 0.0, 0.0], "cov": [1.0] * 16, "status": "confirmed"}
    estimate = decode(msgpack.packb({**data, "fused_up_to": [2, 5]}), TargetEstimate)
    assert estimate.fused_up_to == (2, 5) and all(type(n) is int for n in estimate.fused_up_to)
    with pytest.raises(BusDecodeError, match=r"^fused_up_to\[1\]: expected an integer"):
        decode(msgpack.packb({**data, "fused_up_to": [2, 1.5]}), TargetEstimate)


def test_unknown_extra_fields_are_ignored() -> None:
    assert decode(_payload(colour="red"), VehicleState) == STATE


def test_command_checks() -> None:
    data = {"_schema": SCHEMA_VERSION, "_type": "formation-command", **COMMAND.__dict__}
    for change, reason in [
        ({"members": [1, 1]}, "members: repeated"),
        ({"r_a": 0.0}, "r_a: must be in"),
        ({"obstacles": [[0, 0, 0, 0, 1, 1]]}, "obstacles: a box needs"),
        ({"leader": 70000}, "leader: vehicle ids"),
        ({"r_cut": 0.0}, "r_cut: must be in"),
        ({"r_cut": "far"}, "r_cut: expected"),
    ]:
        with pytest.raises(BusDecodeError, match=rf"^{reason}"):
            decode(msgpack.packb({**data, **change}), FormationCommand)


def test_action_checks() -> None:
    data = {"_schema": SCHEMA_VERSION, "_type": "action", "t": 1.0, "seq": 1}
    for change, reason in [
        ({"action": "dance"}, "action: one of arm-takeoff"),
        ({"action": "land", "vehicles": [0]}, "vehicles: vehicle ids"),
        ({}, "action: missing required key"),
    ]:
        with pytest.raises(BusDecodeError, match=rf"^{reason}"):
            decode(msgpack.packb({**data, **change}), ActionRequest)
    everyone = ActionRequest(t=1.0, seq=1, action="hold")
    assert everyone.applies_to(7)
    assert not ActionRequest(t=1.0, seq=1, action="hold", vehicles=(1,)).applies_to(7)


@SETTINGS
@given(st.binary(max_size=400))
def test_random_bytes_never_raise_anything_else(payload: bytes) -> None:
    for kind in MESSAGE_TYPES:
        with contextlib.suppress(BusDecodeError):
            decode(payload, kind)
