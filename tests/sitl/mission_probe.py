"""The mission protocol as a ground station speaks it, against one vehicle, run as its own
process: `python -m tests.sitl.mission_probe URL SYSID`. It prints one JSON line: the
transcript of what the vehicle answered, comparable between autopilots (no times, no
home coordinates), so that the emulator's answers can be held against a real autopilot's.

First DO_REPOSITIONs on the ground (above home, and AMSL without and with the
change-mode flag: the result and the mode after it); then, for the mission, the geofence
and the rally points in turn: the list downloaded from the fresh vehicle, an upload (the
vehicle's requests and its MISSION_ACK), the list downloaded again (each item's command
and frame, and whether its coordinates are the uploaded ones), a MISSION_CLEAR_ALL and the
list after it (asked again for up to CLEARED s while it still holds items: PX4 SIH gave the
old mission's count to the downloads after its clear's ack, once right after it, once for
over 5 s on a loaded machine, its items then timing out). An answer that never comes is
"timeout".
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.sitl.gcs_link import GcsLink

GCS_SYSID, GCS_COMPID = 250, mavlink.MAV_COMP_ID_MISSIONPLANNER
#: Seconds an answer may take, and requests the probe repeats at most.
ANSWER = 2.0
ATTEMPTS = 3
#: Seconds an autopilot may take to be ready for a reposition (ArduCopter's EKF: 20-40 s).
READY = 60.0
#: Seconds a vehicle may take to apply a MISSION_CLEAR_ALL it acknowledged (a download of a
#: stale list whose items time out takes ATTEMPTS x ANSWER s per item).
CLEARED = 30.0
#: Degrees off home of the uploaded items (about 10-30 m), altitudes (m).
OFFSETS = ((1e-4, 1e-4, 10.0), (2e-4, -1e-4, 15.0), (-1e-4, 2e-4, 20.0), (-2e-4, -2e-4, 10.0))


def _items(kind: int, home: tuple[float, float]) -> list[tuple[int, int, float, list[float]]]:
    """(command, frame, param1, [lat, lon, alt]) of the items uploaded for one mission type."""
    spots = [[home[0] + dlat, home[1] + dlon, alt] for dlat, dlon, alt in OFFSETS]
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    if kind == mavlink.MAV_MISSION_TYPE_MISSION:
        return [(mavlink.MAV_CMD_NAV_WAYPOINT, rel, 0.0, s) for s in [spots[0], *spots[:3]]]
    if kind == mavlink.MAV_MISSION_TYPE_FENCE:
        vertex = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
        return [(vertex, mavlink.MAV_FRAME_GLOBAL_INT, 4.0, [*s[:2], 0.0]) for s in spots]
    return [(mavlink.MAV_CMD_NAV_RALLY_POINT, rel, 0.0, spots[1])]


class MissionProbe:
    def __init__(self, url: str, sysid: int) -> None:
        self.sysid = sysid
        self.link = GcsLink(url, GCS_SYSID, GCS_COMPID)

    def recv(self, types: list[str], within: float = ANSWER) -> Any:
        """The vehicle's next message of `types` within `within` s (None), beating 1 Hz."""
        end = time.monotonic() + within
        return self.link.recv(types, end, lambda msg: msg.get_srcSystem() == self.sysid)

    def home(self) -> tuple[float, float, float]:
        """The vehicle's position (deg, deg, m AMSL), once it reports one."""
        end = time.monotonic() + 60.0
        while time.monotonic() < end:
            self.link.mav.command_long_send(
                self.sysid, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 2e5, 0, 0, 0, 0, 0,
            )  # fmt: skip
            msg = self.recv(["GLOBAL_POSITION_INT"])
            if msg is not None and (msg.lat, msg.lon) != (0, 0):
                return msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        raise SystemExit("no position in 60 s")

    def download(self, kind: int, uploaded: list[list[float]]) -> dict[str, Any]:
        """The vehicle's list of `kind`: its count and per item (command, frame, same)."""
        count = None
        for _ in range(ATTEMPTS):
            self.link.mav.mission_request_list_send(self.sysid, 1, kind)
            count = self.recv(["MISSION_COUNT"])
            if count is not None:
                break
        if count is None:
            return {"count": "timeout"}
        items: list[Any] = []
        for seq in range(count.count):
            item = None
            for _ in range(ATTEMPTS):
                self.link.mav.mission_request_int_send(self.sysid, 1, seq, kind)
                item = self.recv(["MISSION_ITEM_INT"])
                if item is not None and item.seq == seq:
                    break
            if item is None:
                items.append("timeout")
                continue
            sent = uploaded[seq] if seq < len(uploaded) else None
            same = sent is not None and (
                abs(item.x * 1e-7 - sent[0]) < 1e-6 and abs(item.y * 1e-7 - sent[1]) < 1e-6
            )
            items.append([item.command, item.frame, item.mission_type, same])
        self.link.mav.mission_ack_send(self.sysid, 1, mavlink.MAV_MISSION_ACCEPTED, kind)
        return {"count": count.count, "items": items}

    def upload(self, kind: int, items: list[tuple[int, int, float, list[float]]]) -> list[str]:
        """MISSION_COUNT, then each item the vehicle asks for: what it asked, its ack."""
        self.link.mav.mission_count_send(self.sysid, 1, len(items), kind)
        said: list[str] = []
        while len(said) < 4 * len(items) + 2:
            msg = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"])
            if msg is None:
                return [*said, "timeout"]
            if msg.get_type() == "MISSION_ACK":
                return [*said, f"MISSION_ACK {msg.type} type {msg.mission_type}"]
            said.append(f"{msg.get_type()} {msg.seq} type {msg.mission_type}")
            command, frame, param1, (lat, lon, alt) = items[msg.seq]
            self.link.mav.mission_item_int_send(
                self.sysid, 1, msg.seq, frame, command, 0, 1, param1, 0, 0, 0,
                round(lat * 1e7), round(lon * 1e7), alt, kind,
            )  # fmt: skip
        return [*said, "too many requests"]

    def clear(self, kind: int) -> str:
        self.link.mav.mission_clear_all_send(self.sysid, 1, kind)
        ack = self.recv(["MISSION_ACK"])
        return "timeout" if ack is None else f"MISSION_ACK {ack.type} type {ack.mission_type}"

    def cleared(self, kind: int) -> dict[str, Any]:
        """The vehicle's list of `kind` after a clear: downloaded until it is empty, or
        the last one after CLEARED s."""
        end = time.monotonic() + CLEARED
        listed = self.download(kind, [])
        while listed["count"] != 0 and time.monotonic() < end:
            self.recv(["HEARTBEAT"])
            listed = self.download(kind, [])
        return listed

    def reposition(
        self, home: tuple[float, float, float], frame: int, change_mode: bool
    ) -> dict[str, Any]:
        """DO_REPOSITION (COMMAND_INT in `frame`) 10 m north and 5 m up, on the ground: the
        result (asked again while the autopilot is not ready for it, up to READY s) and
        the mode after."""
        alt = 5.0 if frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT else home[2] + 5.0
        result: Any = "timeout"
        end = time.monotonic() + READY
        while time.monotonic() < end:
            self.link.mav.command_int_send(
                self.sysid, 1, frame, mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1.0,
                float(change_mode), 0.0, float("nan"), round((home[0] + 1e-4) * 1e7),
                round(home[1] * 1e7), alt,
            )  # fmt: skip
            ack = self.recv(["COMMAND_ACK"])
            if ack is None or ack.command != mavlink.MAV_CMD_DO_REPOSITION:
                continue
            result = ack.result
            if result not in (mavlink.MAV_RESULT_FAILED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED):
                break
            self.recv(["HEARTBEAT"])  # not ready yet: ask again at its next heartbeat
        beat = None
        for _ in range(3):  # the first heartbeat after the answer may predate the switch
            beat = self.recv(["HEARTBEAT"])
        return {"result": result, "mode": None if beat is None else beat.custom_mode}

    def transcript(self) -> dict[str, Any]:
        home = self.home()
        lat_lon = home[:2]
        relative, amsl = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_INT
        out: dict[str, Any] = {
            "reposition, relative altitude": self.reposition(home, relative, False),
            "reposition": self.reposition(home, amsl, False),
            "reposition, change mode": self.reposition(home, amsl, True),
        }
        for kind, name in ((0, "mission"), (1, "fence"), (2, "rally")):
            items = _items(kind, lat_lon)
            coords = [c for *_, c in items]
            out[name] = {
                "fresh": self.download(kind, []),
                "upload": self.upload(kind, items),
                "downloaded": self.download(kind, coords),
                "clear": self.clear(kind),
                "cleared": self.cleared(kind),
            }
        return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("url")
    p.add_argument("sysid", type=int)
    args = p.parse_args(argv)
    print(json.dumps(MissionProbe(args.url, args.sysid).transcript()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
