"""The MAVLink mission protocol of one emulated vehicle: its mission, geofence and rally
point lists, uploaded (MISSION_COUNT, the vehicle asks for each item with
MISSION_REQUEST_INT, MISSION_ACK), downloaded (MISSION_REQUEST_LIST, MISSION_COUNT, each
MISSION_ITEM_INT asked for) and cleared (MISSION_CLEAR_ALL), as the real autopilots answer
them (tests/sitl/test_mission_protocol.py holds the two side by side).

The autopilots differ (`Conventions`, measured on ArduCopter 4.8 and PX4 1.17 SITL):
ArduCopter keeps home as the mission's item 0 (a fresh mission downloads as that one item,
an uploaded item 0 is replaced by home, a cleared mission has none), asks for items with
MISSION_REQUEST and gives them back in the frames without _INT (GLOBAL_RELATIVE_ALT_INT
comes back as GLOBAL_RELATIVE_ALT); PX4's lists are what was uploaded, asked for with
MISSION_REQUEST_INT.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sim_vehicle.codec import MAV, Message
from vehicle_link.mavlink_units import degrees_e7_rounded

# MAV_MISSION_TYPE
MISSION, FENCE, RALLY = 0, 1, 2
TYPES = (MISSION, FENCE, RALLY)
# MAV_MISSION_RESULT
ACCEPTED, ERROR, UNSUPPORTED, NO_SPACE, INVALID_SEQUENCE = 0, 1, 3, 4, 13
#: Items a list may hold.
CAPACITY = 500
CMD_NAV_WAYPOINT = 16
FRAME_GLOBAL = 0
#: MAV_FRAME *_INT -> the frame ArduPilot reports the item in.
FLOAT_FRAMES = {5: 0, 6: 3, 11: 10}


@dataclass(frozen=True)
class Conventions:
    """How one autopilot keeps its lists: home as the mission's item 0, the request it
    asks for items with, whether it reports the *_INT frames without _INT."""

    home_item: bool = False
    request: str = "MISSION_REQUEST_INT"
    float_frames: bool = False


ARDUPILOT = Conventions(home_item=True, request="MISSION_REQUEST", float_frames=True)
PX4 = Conventions()


@dataclass(frozen=True)
class Item:
    """One stored item: MISSION_ITEM_INT's fields (x, y: degE7; z: m)."""

    frame: int
    command: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float


@dataclass
class _Upload:
    kind: int
    count: int
    to: tuple[int, int]  # the uploader's (system, component)
    items: list[Item] = field(default_factory=list)


class MissionItems:
    """One vehicle's lists, kept by `conventions`; `home` gives its home (lat deg, lon deg,
    alt m AMSL) for a home item."""

    def __init__(
        self, conventions: Conventions, home: Callable[[], tuple[float, float, float]]
    ) -> None:
        self.conventions, self._home = conventions, home
        self.lists: dict[int, list[Item | None]] = {kind: [] for kind in TYPES}
        if conventions.home_item:
            self.lists[MISSION] = [None]  # None: home, as it is when asked for
        self._upload: _Upload | None = None

    def handle(self, msg: Any) -> list[Message]:
        """The replies to one mission-protocol message addressed to this vehicle."""
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if kind == "MISSION_ACK":  # the end of a download: nothing to answer
            return []
        if mission_type not in TYPES:
            return [self._ack(src, UNSUPPORTED, mission_type)]
        if kind == "MISSION_REQUEST_LIST":
            return [MAV.mission_count_encode(*src, len(self.lists[mission_type]), mission_type)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._item(src, int(msg.seq), mission_type)
        if kind == "MISSION_CLEAR_ALL":
            self.lists[mission_type] = []
            self._upload = None
            return [self._ack(src, ACCEPTED, mission_type)]
        if kind == "MISSION_COUNT":
            return self._begin(src, int(msg.count), mission_type)
        if kind == "MISSION_ITEM_INT":
            return self._receive(src, msg, mission_type)
        return []

    def _home_item(self) -> Item:
        lat, lon, alt = self._home()
        return Item(FRAME_GLOBAL, CMD_NAV_WAYPOINT, 1, (0.0, 0.0, 0.0, 0.0),
                    degrees_e7_rounded(lat), degrees_e7_rounded(lon), alt)  # fmt: skip

    def _item(self, src: tuple[int, int], seq: int, kind: int) -> list[Message]:
        items = self.lists[kind]
        if not 0 <= seq < len(items):
            return [self._ack(src, INVALID_SEQUENCE, kind)]
        it = items[seq] or self._home_item()
        frame = FLOAT_FRAMES.get(it.frame, it.frame) if self.conventions.float_frames else it.frame
        return [
            MAV.mission_item_int_encode(
                *src,
                seq,
                frame,
                it.command,
                0,
                it.autocontinue,
                *it.params,
                it.x,
                it.y,
                it.z,
                kind,
            )
        ]

    def _request(self, src: tuple[int, int], seq: int, kind: int) -> Message:
        if self.conventions.request == "MISSION_REQUEST":
            return MAV.mission_request_encode(*src, seq, kind)
        return MAV.mission_request_int_encode(*src, seq, kind)

    def _begin(self, src: tuple[int, int], count: int, kind: int) -> list[Message]:
        if count > CAPACITY:
            return [self._ack(src, NO_SPACE, kind)]
        if count == 0:
            self.lists[kind] = []
            return [self._ack(src, ACCEPTED, kind)]
        self._upload = _Upload(kind, count, src)
        return [self._request(src, 0, kind)]

    def _receive(self, src: tuple[int, int], msg: Any, kind: int) -> list[Message]:
        up = self._upload
        if up is None or up.kind != kind or up.to != src:
            return [self._ack(src, ERROR, kind)]
        seq = int(msg.seq)
        if seq != len(up.items):  # a repeat or one ahead: ask again for the one wanted
            return [self._request(src, len(up.items), kind)]
        up.items.append(
            Item(
                int(msg.frame),
                int(msg.command),
                int(msg.autocontinue),
                (msg.param1, msg.param2, msg.param3, msg.param4),
                int(msg.x),
                int(msg.y),
                float(msg.z),
            )
        )
        if len(up.items) < up.count:
            return [self._request(src, len(up.items), kind)]
        stored: list[Item | None] = list(up.items)
        if kind == MISSION and self.conventions.home_item:
            stored[0] = None  # item 0 is home, whatever was sent
        self.lists[kind], self._upload = stored, None
        return [self._ack(src, ACCEPTED, kind)]

    @staticmethod
    def _ack(src: tuple[int, int], result: int, kind: int) -> Message:
        return MAV.mission_ack_encode(*src, result, kind)
