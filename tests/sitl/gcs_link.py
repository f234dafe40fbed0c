"""A ground station's MAVLink link for the SITL probe processes: it waits for messages
while keeping a 1 Hz GCS heartbeat going, as the autopilots need of their ground station."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink


class GcsLink:
    """`url` opened as system `sysid`, component `compid`; `mav` sends."""

    def __init__(self, url: str, sysid: int, compid: int) -> None:
        self.connection = mavutil.mavlink_connection(
            url, source_system=sysid, source_component=compid, dialect="ardupilotmega"
        )
        self.mav = self.connection.mav
        self._beat = 0.0

    def recv(self, types: list[str], until: float, accept: Callable[[Any], bool]) -> Any:
        """The next message of `types` that `accept` takes, before time.monotonic() reaches
        `until` (None if none), the heartbeat sent every second meanwhile."""
        while (left := until - time.monotonic()) > 0:
            if time.monotonic() - self._beat >= 1.0:
                self._beat = time.monotonic()
                gcs, no_autopilot = mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID
                self.mav.heartbeat_send(gcs, no_autopilot, 0, 0, 0)
            msg = self.connection.recv_match(type=types, blocking=True, timeout=min(left, 0.2))
            if msg is not None and accept(msg):
                return msg
        return None
