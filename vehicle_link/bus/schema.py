"""The swarm bus wire schema, version 1: message records and their msgpack encoding.

Every payload is a msgpack map {"_schema": SCHEMA_VERSION, "_type": <message type>,
<fields>}; the reserved keys start with an underscore, field names never do.
Positions are mission-frame ENU metres, velocities m/s, accelerations m/s^2, times t in
seconds on the bus clock (the ground station's UTC, or the emulator's published simulated
clock), seq a per-publisher sequence number. Decoding validates everything at the boundary
and raises `BusDecodeError` with a short reason; it never returns a half-checked message.
Unknown extra fields are ignored, so fields may be added within a version; anything that
changes the meaning of a field needs a new version.

Why msgpack: for a vehicle state (the most frequent message) the bare codec measured
1.5 µs to encode and 2.2 µs to decode, 216 bytes, against JSON's 6.7 µs, 6.8 µs and
287 bytes on the development machine (`bench/bus_encoding.py` repeats the measurement);
unlike a fixed struct layout it lets fields be added without breaking older readers.
`encode` costs 2.3 µs a state and `decode` with all its validation 7.0 µs (3.2 times the
bare decode), the checks compiled once per message type (`vehicle_link.records`).
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import Any, Final, TypeVar

import msgpack

from vehicle_link.clock import clock
from vehicle_link.records import RecordError, build_record

SCHEMA_VERSION: Final = 1

#: Range limits applied at decode time.
MAX_COORD = 1e6  # m
MAX_SPEED = 300.0  # m/s
MAX_ACCEL = 100.0  # m/s^2
MAX_ID = 65535
MAX_PAYLOAD = 64 * 1024  # bytes

#: Agent states published in `VehicleState.status` and `StatusEvent.status`.
STATUSES: Final = (
    "starting",
    "connecting",
    "ready",
    "taking-off",
    "staging",
    "flying",
    "holding",
    "landing",
    "landed",
    "override",  # a pilot or the autopilot's own failsafe flies the vehicle in another mode
    "link-lost",
    "stopped",
)
#: The agents' status while they fly to their start positions (the formation waits).
STAGING: Final = "staging"
TRACK_STATUSES: Final = ("tentative", "confirmed", "coasting", "lost")
#: Operator actions a ground station may request of agents (`ActionRequest.action`):
#: arm and take off (then join the formation), start (fly the formation again after a
#: hold), hold position, land, return to launch.
ACTIONS: Final = ("arm-takeoff", "start", "hold", "land", "rtl")

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
#: Obstacle box: centre x, y, z and half-extents l1, l2, l3 (m).
Box = tuple[float, float, float, float, float, float]


def bus_clock() -> float:
    """The bus clock: UTC seconds (every `t` on the bus), the process's clock's."""
    return clock().now()


class BusDecodeError(ValueError):
    """A payload that was dropped; str() is the reason, short and stable for counting."""


def _check_header(obj: Any) -> None:
    if not (math.isfinite(obj.t) and obj.t >= 0):
        raise ValueError(f"t: must be a finite time >= 0 s, got {obj.t!r}")
    if not 0 <= obj.seq < 2**63:
        raise ValueError(f"seq: out of range, got {obj.seq!r}")


def _check_id(name: str, value: int) -> None:
    if not 1 <= value <= MAX_ID:
        raise ValueError(f"{name}: vehicle ids are 1..{MAX_ID}, got {value!r}")


def _check_ids(name: str, values: tuple[int, ...]) -> None:
    bad = [value for value in values if not 1 <= value <= MAX_ID]
    if bad:
        _check_id(name, bad[0])


def _check_norm(name: str, vec: tuple[float, ...], limit: float) -> None:
    if math.hypot(*vec) > limit:
        raise ValueError(f"{name}: magnitude over {limit:g}")


@dataclass(frozen=True)
class VehicleState:
    """A vehicle's state as its agent sees it (published at the control rate)."""

    id: int
    t: float
    seq: int
    p: Vec3
    v: Vec3
    autopilot: str
    mode: str
    armed: bool
    status: str
    battery: float | None = None  # remaining fraction 0..1
    missed: int = 0  # control deadlines the agent's loop passed without a step, so far
    mavlink_lost: int = 0  # messages its MAVLink link missed (sequence gaps), this link
    mavlink_received: int = 0  # and those it received

    TYPE: typing.ClassVar[str] = "state"

    def __post_init__(self) -> None:
        _check_header(self)
        _check_id("id", self.id)
        _check_norm("p", self.p, MAX_COORD)
        _check_norm("v", self.v, MAX_SPEED)
        if self.status not in STATUSES:
            raise ValueError(f"status: unknown status {self.status!r}")
        if self.battery is not None and not 0.0 <= self.battery <= 1.0:
            raise ValueError(f"battery: must be a fraction 0..1, got {self.battery!r}")
        for name in ("missed", "mavlink_lost", "mavlink_received"):
            if not 0 <= getattr(self, name) < 2**63:
                raise ValueError(f"{name}: must be a count >= 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Observation:
    """One camera observation of the target by drone `observer`: position (x, y) with 1-σ
    horizontal accuracy h_acc (m), optionally velocity with vel_acc (m/s) and range dist (m).
    """

    observer: int
    t: float
    seq: int
    p: Vec2
    h_acc: float
    v: Vec2 | None = None
    vel_acc: float | None = None
    dist: float | None = None

    TYPE: typing.ClassVar[str] = "observation"

    def __post_init__(self) -> None:
        _check_header(self)
        _check_id("observer", self.observer)
        _check_norm("p", self.p, MAX_COORD)
        if not 0.0 < self.h_acc <= 1e4:
            raise ValueError(f"h_acc: must be in (0, 1e4] m, got {self.h_acc!r}")
        if self.v is not None:
            _check_norm("v", self.v, MAX_SPEED)
            if self.vel_acc is None or not 0.0 < self.vel_acc <= 1e3:
                raise ValueError("vel_acc: a velocity needs an accuracy in (0, 1e3] m/s")
        if self.dist is not None and not 0.0 <= self.dist <= MAX_COORD:
            raise ValueError(f"dist: out of range, got {self.dist!r}")


@dataclass(frozen=True)
class FormationCommand:
    """The ground station's command to every agent: the centre (position, velocity,
    acceleration), the members forming the sphere, the leader (None: virtual centre), the
    sphere-law gains (the mission's `FormationGains` as flown: radial_scale fitted to the
    vehicle's response, r_cut the repulsion's neighbour cut-off, m, None for the exact sum)
    and the obstacle boxes. The agents fly these gains, never their own copy's."""

    t: float
    seq: int
    centre: Vec3
    v_c: Vec3
    a_c: Vec3
    members: tuple[int, ...]
    r_a: float
    k_s: float
    k_r: float
    saturation: float
    leader: int | None = None
    obstacles: tuple[Box, ...] = ()
    radial_scale: float = 1.0
    r_cut: float | None = None

    TYPE: typing.ClassVar[str] = "formation-command"

    def __post_init__(self) -> None:
        _check_header(self)
        _check_norm("centre", self.centre, MAX_COORD)
        _check_norm("v_c", self.v_c, MAX_SPEED)
        _check_norm("a_c", self.a_c, MAX_ACCEL)
        _check_ids("members", self.members)
        if len(set(self.members)) != len(self.members):
            raise ValueError("members: repeated vehicle id")
        if self.leader is not None:
            _check_id("leader", self.leader)
        for name in ("r_a", "k_s", "saturation"):
            if not 0.0 < getattr(self, name) <= 1e4:
                raise ValueError(f"{name}: must be in (0, 1e4], got {getattr(self, name)!r}")
        if not 0.0 <= self.k_r <= 1e4:
            raise ValueError(f"k_r: must be in [0, 1e4], got {self.k_r!r}")
        if not 0.0 < self.radial_scale <= 1.0:
            raise ValueError(f"radial_scale: must be in (0, 1], got {self.radial_scale!r}")
        if self.r_cut is not None and not 0.0 < self.r_cut <= MAX_COORD:
            raise ValueError(f"r_cut: must be in (0, {MAX_COORD:g}], got {self.r_cut!r}")
        for box in self.obstacles:
            if min(box[3:]) <= 0 or _any_large(box):
                raise ValueError("obstacles: a box needs half-extents > 0 and sane coordinates")


@dataclass(frozen=True)
class TargetEstimate:
    """The fused target track: state x = (x, y, vx, vy) and its 4x4 covariance, row-major;
    fused_up_to: (observer, seq) of the last observation the tracker had taken when it
    computed the estimate ((0, 0) before any; None from a ground station that did not
    say), so that a replay fuses exactly those."""

    t: float
    seq: int
    x: tuple[float, float, float, float]
    cov: tuple[float, ...]
    status: str
    fused_up_to: tuple[int, int] | None = None

    TYPE: typing.ClassVar[str] = "target-estimate"

    def __post_init__(self) -> None:
        _check_header(self)
        _check_norm("x", self.x[:2], MAX_COORD)
        _check_norm("x", self.x[2:], MAX_SPEED)
        if len(self.cov) != 16:
            raise ValueError(f"cov: expected 16 numbers (4x4), got {len(self.cov)}")
        if self.status not in TRACK_STATUSES:
            raise ValueError(f"status: unknown track status {self.status!r}")


@dataclass(frozen=True)
class StatusEvent:
    """An agent's state transition (also logged): new status and a human-readable detail."""

    id: int
    t: float
    seq: int
    status: str
    detail: str = ""

    TYPE: typing.ClassVar[str] = "status"

    def __post_init__(self) -> None:
        _check_header(self)
        _check_id("id", self.id)
        if self.status not in STATUSES:
            raise ValueError(f"status: unknown status {self.status!r}")
        if len(self.detail) > 500:
            raise ValueError("detail: longer than 500 characters")


@dataclass(frozen=True)
class ActionRequest:
    """An operator's action for some agents: `vehicles` lists the ids it is for (empty:
    every agent of the mission); `origin` names who asked (for the log)."""

    t: float
    seq: int
    action: str
    vehicles: tuple[int, ...] = ()
    origin: str = ""

    TYPE: typing.ClassVar[str] = "action"

    def __post_init__(self) -> None:
        _check_header(self)
        if self.action not in ACTIONS:
            raise ValueError(f"action: one of {', '.join(ACTIONS)}, got {self.action!r}")
        _check_ids("vehicles", self.vehicles)
        if len(self.origin) > 100:
            raise ValueError("origin: longer than 100 characters")

    def applies_to(self, vehicle_id: int) -> bool:
        return not self.vehicles or vehicle_id in self.vehicles


def _any_large(values: tuple[float, ...]) -> bool:
    return any(abs(v) > MAX_COORD for v in values)


Message = (
    VehicleState | Observation | FormationCommand | TargetEstimate | StatusEvent | ActionRequest
)
M = TypeVar(
    "M", VehicleState, Observation, FormationCommand, TargetEstimate, StatusEvent, ActionRequest
)
MESSAGE_TYPES = (
    VehicleState,
    Observation,
    FormationCommand,
    TargetEstimate,
    StatusEvent,
    ActionRequest,
)
_KINDS: dict[str, type[Message]] = {kind.TYPE: kind for kind in MESSAGE_TYPES}


def encode(message: Message) -> bytes:
    """The wire form of a message (its fields in declaration order: a message's __dict__
    holds exactly its fields, whether made by its class or by `decode`)."""
    return bytes(msgpack.packb({"_schema": SCHEMA_VERSION, "_type": message.TYPE, **vars(message)}))


def _unpack(payload: bytes) -> dict[str, Any]:
    if len(payload) > MAX_PAYLOAD:
        raise BusDecodeError("too large")
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (ValueError, msgpack.UnpackException, TypeError):
        raise BusDecodeError("not msgpack") from None
    if not isinstance(data, dict):
        raise BusDecodeError("not a map")
    version = data.get("_schema")
    if type(version) is not int or version != SCHEMA_VERSION:  # true is not 1
        raise BusDecodeError("wrong version")
    return data


def _build(data: dict[str, Any], kind: type[Any]) -> Any:
    try:
        return build_record(kind, data, strict=False)  # ignores the reserved keys too
    except RecordError as exc:
        raise BusDecodeError(f"{exc.key}: {exc.reason}") from None


def decode(payload: bytes, kind: type[M]) -> M:
    """Validate and decode a payload expected to hold a `kind` message.

    Raises BusDecodeError with one of the reasons: "too large", "not msgpack", "not a map",
    "wrong version", "wrong type", or "<field>: <problem>"."""
    data = _unpack(payload)
    if data.get("_type") != kind.TYPE:
        raise BusDecodeError("wrong type")
    return typing.cast(M, _build(data, kind))


def decode_any(payload: bytes) -> Message:
    """Validate and decode a payload of any message type (recorders, monitors); the
    reasons are those of `decode`, "unknown type" for a type this version does not know."""
    data = _unpack(payload)
    kind = _KINDS.get(str(data.get("_type")))
    if kind is None:
        raise BusDecodeError("unknown type")
    return typing.cast(Message, _build(data, kind))
