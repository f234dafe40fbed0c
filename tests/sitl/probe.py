"""A MAVLink probe of one SITL instance, run as its own process (inside the test's network
namespace): `python -m tests.sitl.probe --agent URL --camera URL --sysid N ...`.

It plays the agent (system id 250, a GCS heartbeat at 1 Hz) on the agent connection string
and a camera component (system id N, component 100) on the camera connection string, and
prints one JSON line per finding, `t` in s since the probe started:

    {"event": "heartbeat", "t", "sysid", "autopilot"}     the autopilot's first HEARTBEAT
    {"event": "param", "name", "value"}                    each --param read back
    {"event": "position", "t", "lat", "lon", "alt", "error_m"}  first GLOBAL_POSITION_INT
                                                           within --tolerance m of --home
    {"event": "camera", "t"}                               the camera's CAMERA_TRACKING_GEO_STATUS
                                                           heard on the agent link
    {"event": "armed", "t"}                                with --arm: arming accepted (then
                                                           disarmed at once)
    {"event": "done"} or {"event": "error", "what"}        last line; exit status 0 or 1
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.sitl.gcs_link import GcsLink
from vehicle_link.doctor import param_value  # (imports mavlink_io: MAVLink 2 framing)
from vehicle_link.frames import geodetic_to_enu
from vehicle_link.mission.schema import Origin

AGENT_SYSID = 250
AGENT_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER
CAMERA_COMPID = mavlink.MAV_COMP_ID_CAMERA
DIALECT = "ardupilotmega"
#: Seconds between repeated requests (message interval, arming, camera reports).
RETRY = 1.0
#: GLOBAL_POSITION_INT rate asked for (Hz).
POSITION_RATE = 10.0


class ProbeError(RuntimeError):
    """A wait that timed out; str() says what was missing."""


def emit(event: str, **fields: Any) -> None:
    print(json.dumps({"event": event, **fields}), flush=True)


class Probe:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.t0 = time.monotonic()
        self.deadline = self.t0 + args.timeout
        self.agent = GcsLink(args.agent, AGENT_SYSID, AGENT_COMPID)

    def now(self) -> float:
        return round(time.monotonic() - self.t0, 2)

    def recv(
        self, types: list[str], what: str, period: float = RETRY, any_system: bool = False
    ) -> Any:
        """The next message of `types` from system --sysid (the autopilot and its camera
        component; any system but the probe's with any_system) within `period` s, None if
        none; ProbeError past the probe's deadline. Keeps the GCS heartbeat going."""
        if time.monotonic() > self.deadline:
            raise ProbeError(f"{what}: nothing within {self.args.timeout:g} s")

        def ours(msg: Any) -> bool:
            source = msg.get_srcSystem()
            return bool(source == self.args.sysid or (any_system and source != AGENT_SYSID))

        return self.agent.recv(types, min(time.monotonic() + period, self.deadline), ours)

    def heartbeat(self) -> None:
        while True:
            msg = self.recv(["HEARTBEAT"], "HEARTBEAT", any_system=True)
            if msg is not None and msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1:
                emit("heartbeat", t=self.now(), sysid=msg.get_srcSystem(), autopilot=msg.autopilot)
                return

    def param(self, name: str) -> None:
        bytewise = self.args.autopilot == "px4"
        while True:
            self.agent.mav.param_request_read_send(self.args.sysid, 1, name.encode(), -1)
            end = time.monotonic() + RETRY
            while time.monotonic() < end:
                msg = self.recv(["PARAM_VALUE"], f"PARAM_VALUE {name}", end - time.monotonic())
                if msg is not None and msg.param_id == name:
                    value = param_value(msg.param_value, msg.param_type, bytewise)
                    emit("param", name=name, value=value)
                    return

    def position(self) -> None:
        home = Origin(*self.args.home)
        last = None
        while True:
            self.agent.mav.command_long_send(
                self.args.sysid, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e6 / POSITION_RATE, 0, 0, 0, 0, 0,
            )  # fmt: skip
            end = time.monotonic() + RETRY
            while time.monotonic() < end:
                try:
                    msg = self.recv(["GLOBAL_POSITION_INT"], "GLOBAL_POSITION_INT near home")
                except ProbeError:
                    raise ProbeError(f"no position near home; last seen: {last}") from None
                if msg is None or (msg.lat == 0 and msg.lon == 0):
                    continue
                lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
                error = float(np.hypot(*geodetic_to_enu(lat, lon, alt, home)[:2]))
                last = {"lat": lat, "lon": lon, "alt": alt, "error_m": round(error, 2)}
                if error <= self.args.tolerance:
                    emit("position", t=self.now(), **last)
                    return

    def camera_relay(self) -> None:
        """Reports from the camera component until one is heard on the agent link (connected
        only now: ArduPilot opens its camera port after the agent's connection)."""
        camera = mavutil.mavlink_connection(
            self.args.camera, source_system=self.args.sysid, source_component=CAMERA_COMPID,
            dialect=DIALECT,
        )  # fmt: skip
        while True:
            lat, lon, alt = self.args.home
            camera.mav.camera_tracking_geo_status_send(
                mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE, int(lat * 1e7), int(lon * 1e7), alt,
                *(math.nan,) * 9,
            )  # fmt: skip
            msg = self.recv(["CAMERA_TRACKING_GEO_STATUS"], "the camera's report")
            if msg is not None and msg.get_srcComponent() == CAMERA_COMPID:
                emit("camera", t=self.now())
                return

    def arm(self) -> None:
        while True:
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            ack = self.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, "arming")
            if ack == mavlink.MAV_RESULT_ACCEPTED:
                emit("armed", t=self.now())
                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
                return
            self.recv(["STATUSTEXT"], "arming")  # refused: the estimate is not ready yet

    def command(self, command: int, p1: float) -> None:
        self.agent.mav.command_long_send(self.args.sysid, 1, command, 0, p1, 0, 0, 0, 0, 0, 0)

    def ack(self, command: int, what: str) -> int | None:
        end = time.monotonic() + RETRY
        while time.monotonic() < end:
            msg = self.recv(["COMMAND_ACK"], what, end - time.monotonic())
            if msg is not None and msg.command == command:
                return int(msg.result)
        return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agent", required=True, help="the agent's connection string")
    p.add_argument("--camera", required=True, help="the camera component's connection string")
    p.add_argument("--sysid", type=int, required=True, help="the autopilot's system id")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), required=True)
    p.add_argument(
        "--home",
        type=lambda s: tuple(float(v) for v in s.split(",")),
        required=True,
        help="LAT,LON,ALT expected home (deg, deg, m AMSL)",
    )
    p.add_argument("--tolerance", type=float, default=3.0, help="m from home (default 3)")
    p.add_argument("--param", action="append", default=[], help="NAME to read back")
    p.add_argument("--arm", action="store_true", help="arm (then disarm) once ready")
    p.add_argument("--timeout", type=float, default=60.0, help="s for the whole probe")
    args = p.parse_args()
    probe = Probe(args)
    try:
        probe.heartbeat()
        for name in args.param:
            probe.param(name)
        probe.position()
        probe.camera_relay()
        if args.arm:
            probe.arm()
    except ProbeError as exc:
        emit("error", what=str(exc))
        return 1
    emit("done", t=probe.now())
    return 0


if __name__ == "__main__":
    sys.exit(main())
