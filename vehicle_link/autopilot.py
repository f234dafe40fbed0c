"""What differs between autopilots: one `Autopilot` subclass per autopilot, in a registry
keyed by the HEARTBEAT's `autopilot` field, over one `MavlinkLink`.

Frames: the agent speaks mission ENU; setpoints leave as SET_POSITION_TARGET_LOCAL_NED in
MAV_FRAME_LOCAL_NED (velocity, optionally acceleration), converted here.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_link.clock import clock
from vehicle_link.frames import ned_of
from vehicle_link.mavlink_io import MAV_RESULT_ACCEPTED, RESULT_TIMEOUT, MavlinkLink, Message
from vehicle_link.mavlink_units import GlobalPosition, degrees_e7_rounded, is_armed

#: A take-off that did not climb: the vehicle stayed below CLIMBED of its take-off altitude
#: for TAKEOFF_TIMEOUT s after the autopilot accepted it, or was disarmed meanwhile.
RESULT_NO_CLIMB = -2
#: Fraction of the take-off altitude above home at which a take-off counts as done.
CLIMBED = 0.9
#: Seconds a take-off gets to climb (ArduCopter spools up ~2 s, then climbs at 1-2.5 m/s).
TAKEOFF_TIMEOUT = 30.0
#: Height above home (m) over which an armed vehicle counts as in the air.
AIRBORNE_HEIGHT = 0.5

# type_mask bits of SET_POSITION_TARGET_*: ignore position, yaw and yaw rate (and
# acceleration unless it is sent): 0b110111000111 / 0b110000000111.
_IGNORE_POS = 0b111
_IGNORE_ACC = 0b111 << 6
_IGNORE_YAW = 0b11 << 10
VELOCITY_MASK = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW
VELOCITY_ACCEL_MASK = _IGNORE_POS | _IGNORE_YAW
#: The REQUEST_DATA_STREAM group (MAV_DATA_STREAM_*) that ArduPilot sends a message in.
DATA_STREAM_OF = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: mavlink.MAV_DATA_STREAM_POSITION,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: mavlink.MAV_DATA_STREAM_POSITION,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: mavlink.MAV_DATA_STREAM_EXTRA1,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: mavlink.MAV_DATA_STREAM_EXTRA2,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: mavlink.MAV_DATA_STREAM_EXTRA3,
}


def result_name(result: int) -> str:
    """A MAV_RESULT by name, as reported in status events and logs."""
    if result == RESULT_TIMEOUT:
        return "no COMMAND_ACK"
    if result == RESULT_NO_CLIMB:
        return "the vehicle did not climb"
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return str(entry.name) if entry is not None else f"MAV_RESULT {result}"


class UnsupportedAutopilotError(ValueError):
    """A HEARTBEAT from an autopilot this agent has no profile for."""


class Autopilot(ABC):
    """The autopilot-specific half of an agent; subclasses register themselves."""

    name: ClassVar[str]
    mav_autopilot: ClassVar[int]
    registry: ClassVar[dict[str, type[Autopilot]]] = {}
    #: Seconds setpoints must have been streaming before `launch` (PX4 wants about 1 s).
    prestream: ClassVar[float] = 0.0
    #: Whether hold setpoints stream while the autopilot does not follow them (on the
    #: ground, taking off, in a mode of its own): PX4 needs them to enter OFFBOARD; on
    #: ArduCopter one cancels a NAV_TAKEOFF and leaves a landed vehicle on the ground.
    idle_stream: ClassVar[bool] = True
    #: The autopilot's setpoint timeout: its parameter, the parameter's default (s) and
    #: what the vehicle does when setpoints stop for longer (said when the agent stalled).
    setpoint_timeout: ClassVar[tuple[str, float, str]]
    #: Streams the autopilot sends on a companion computer's link faster than anything
    #: on it needs them, message id -> Hz (0: off), asked for with the agent's own: each
    #: costs the agent's process a parse per message (on its link only; the autopilot's
    #: other links keep their rates).
    quieted: ClassVar[Mapping[int, float]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        Autopilot.registry[cls.name] = cls

    def __init__(self, link: MavlinkLink) -> None:
        self.link = link

    @staticmethod
    def for_heartbeat(heartbeat: Message) -> type[Autopilot]:
        """The profile for a HEARTBEAT's autopilot field."""
        for profile in Autopilot.registry.values():
            if profile.mav_autopilot == heartbeat.autopilot:
                return profile
        raise UnsupportedAutopilotError(
            f"autopilot: MAV_AUTOPILOT {heartbeat.autopilot} is not supported"
        )

    @staticmethod
    def named(name: str) -> type[Autopilot]:
        try:
            return Autopilot.registry[name]
        except KeyError:
            known = ", ".join(sorted(Autopilot.registry))
            raise UnsupportedAutopilotError(f"autopilot: one of {known}, got {name!r}") from None

    # --- per autopilot --------------------------------------------------------------------
    @abstractmethod
    def mode_name(self, heartbeat: Message) -> str:
        """The mode's name, as the autopilot's own ground stations show it."""

    @abstractmethod
    def in_offboard(self, heartbeat: Message) -> bool:
        """True in the mode that obeys external setpoints (GUIDED, OFFBOARD)."""

    @abstractmethod
    async def enter_offboard(self) -> int:
        """Switch to the setpoint-following mode; the MAV_RESULT. PX4 requires setpoints to
        be streaming already (> 2 Hz) when this is called."""

    @abstractmethod
    async def hold(self) -> int:
        """Switch to the autopilot's own position hold; the MAV_RESULT."""

    @abstractmethod
    async def takeoff(self, altitude: float) -> int:
        """Start a take-off to `altitude` m above home (after arming); the MAV_RESULT."""

    @abstractmethod
    async def launch(self, altitude: float) -> int:
        """From armed on the ground to flying on setpoints; the first failing MAV_RESULT or
        MAV_RESULT_ACCEPTED. Setpoints must already be streaming if `idle_stream`
        (PX4 needs them), and must not stream before it returns otherwise."""

    async def prepare_arming(self) -> int:
        """What the autopilot needs before it arms for a launch; the MAV_RESULT."""
        return int(MAV_RESULT_ACCEPTED)

    async def arm_when_ready(self, timeout: float) -> int:
        """`prepare_arming`, then arm, retrying both while the autopilot refuses because its
        estimate is not ready (retries are paced by its SYS_STATUS); the last MAV_RESULT."""
        deadline = clock().monotonic() + timeout
        while True:
            result = await self.prepare_arming()
            if result == MAV_RESULT_ACCEPTED:
                result = await self.arm()
            if result == MAV_RESULT_ACCEPTED or clock().monotonic() > deadline:
                return result
            await self.link.wait_message("SYS_STATUS", 2.0)

    # --- common MAVLink ---------------------------------------------------------------------
    def armed(self, heartbeat: Message | None = None) -> bool:
        """Whether a HEARTBEAT (default: the latest) says the vehicle is armed."""
        beat = self.link.heartbeat if heartbeat is None else heartbeat
        return beat is not None and is_armed(beat)

    async def arm(self, arm: bool = True) -> int:
        return await self.link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    async def land(self) -> int:
        return await self.link.command(mavlink.MAV_CMD_NAV_LAND)

    async def rtl(self) -> int:
        return await self.link.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    async def request_streams(self, rates: Mapping[int, float]) -> dict[int, int]:
        """Ask for each message id at its rate (Hz) with SET_MESSAGE_INTERVAL. For the ones
        not accepted (firmware older than the command), fall back to REQUEST_DATA_STREAM:
        each one's stream group (`DATA_STREAM_OF`) at the highest rate asked of the group,
        after MAV_DATA_STREAM_ALL at the rate of those of no known group (the groups then
        override it). A rate of 0 stops the message (interval -1), with no fallback.
        Returns the SET_MESSAGE_INTERVAL MAV_RESULT per message id."""
        results: dict[int, int] = {}
        for msg_id, hz in rates.items():
            results[msg_id] = await self.link.command(
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / hz if hz > 0 else -1.0
            )
        groups: dict[int, float] = {}
        for msg_id, hz in rates.items():
            if results[msg_id] != MAV_RESULT_ACCEPTED and hz > 0:
                group = DATA_STREAM_OF.get(msg_id, mavlink.MAV_DATA_STREAM_ALL)
                groups[group] = max(hz, groups.get(group, 0.0))
        target = self.link.target_system
        if target is None:  # no autopilot heard yet: every command timed out
            return results
        for group, hz in sorted(groups.items()):  # MAV_DATA_STREAM_ALL (0) first
            self.link.send(
                self.link.mav.request_data_stream_encode(
                    target, mavlink.MAV_COMP_ID_AUTOPILOT1, group, max(round(hz), 1), 1
                )
            )
        return results

    def send_velocity(
        self,
        v_enu: NDArray[np.float64],
        a_enu: NDArray[np.float64] | None,
        at: tuple[float, float, float] | None = None,
    ) -> None:
        """Stream one velocity (+ acceleration feed-forward) setpoint, ENU in, NED out; with
        `at` (latitude, longitude in degrees, altitude in m AMSL), the position it goes
        with (SET_POSITION_TARGET_GLOBAL_INT), which the autopilot's position loop holds."""
        if self.link.target_system is None:
            return
        vx, vy, vz = ned_of(np.asarray(v_enu, dtype=float))
        if a_enu is not None and np.all(np.isfinite(a_enu)):
            (ax, ay, az), mask = ned_of(np.asarray(a_enu, dtype=float)), VELOCITY_ACCEL_MASK
        else:
            ax = ay = az = 0.0
            mask = VELOCITY_MASK
        target = (0, self.link.target_system, mavlink.MAV_COMP_ID_AUTOPILOT1)
        rest = (vx, vy, vz, ax, ay, az, 0.0, 0.0)
        if at is None:
            message = self.link.mav.set_position_target_local_ned_encode(
                *target, mavlink.MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0, *rest
            )
        else:
            lat_deg, lon_deg, alt_amsl_m = at
            message = self.link.mav.set_position_target_global_int_encode(
                *target,
                mavlink.MAV_FRAME_GLOBAL_INT,
                mask & ~_IGNORE_POS,
                degrees_e7_rounded(lat_deg),
                degrees_e7_rounded(lon_deg),
                alt_amsl_m,
                *rest,
            )
        self.link.send(message)

    async def _set_custom_mode(self, main: float, sub: float = 0.0) -> int:
        return await self.link.command(
            mavlink.MAV_CMD_DO_SET_MODE, float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), main, sub
        )


class ArduPilot(Autopilot):
    """ArduCopter: GUIDED obeys setpoints; velocity setpoints time out after GUID_TIMEOUT."""

    name = "ardupilot"
    mav_autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    idle_stream = False
    setpoint_timeout = ("GUID_TIMEOUT", 3.0, "brakes and holds in GUIDED")
    MODES: ClassVar[dict[int, str]] = {
        0: "STABILIZE",
        2: "ALT_HOLD",
        3: "AUTO",
        4: "GUIDED",
        5: "LOITER",
        6: "RTL",
        9: "LAND",
        16: "POSHOLD",
        17: "BRAKE",
    }
    GUIDED, LOITER = 4, 5

    def mode_name(self, heartbeat: Message) -> str:
        return self.MODES.get(heartbeat.custom_mode, f"MODE({heartbeat.custom_mode})")

    def in_offboard(self, heartbeat: Message) -> bool:
        return bool(heartbeat.custom_mode == self.GUIDED)

    async def enter_offboard(self) -> int:
        return await self._set_custom_mode(self.GUIDED)

    async def hold(self) -> int:
        return await self._set_custom_mode(self.LOITER)

    async def prepare_arming(self) -> int:
        """GUIDED before arming: ArduCopter does not arm in LAND or RTL (where a landing
        leaves it), and GUIDED is the mode the take-off needs."""
        return await self.enter_offboard()

    async def takeoff(self, altitude: float) -> int:
        return await self.link.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude)

    async def launch(self, altitude: float) -> int:
        """GUIDED, NAV_TAKEOFF, then wait for the climb: ArduCopter does not climb off the
        ground on velocity setpoints, and a setpoint during the take-off cancels it."""
        result = await self.enter_offboard()
        if result != MAV_RESULT_ACCEPTED:
            return result
        result = await self.takeoff(altitude)
        if result != MAV_RESULT_ACCEPTED:
            return result
        return await self._climbed(CLIMBED * altitude, TAKEOFF_TIMEOUT)

    async def _climbed(self, height: float, timeout: float) -> int:
        """Until the vehicle reports `height` m above home (GLOBAL_POSITION_INT relative_alt);
        RESULT_NO_CLIMB if it is disarmed first, or still on the ground (below AIRBORNE_HEIGHT m)
        after `timeout` s (a slow climb in the air is left to the setpoints)."""
        deadline = clock().monotonic() + timeout
        since, position = clock().monotonic(), None
        while (left := deadline - clock().monotonic()) > 0:
            fresh = await self.link.wait_message("GLOBAL_POSITION_INT", min(left, 1.0))
            if fresh is not None:
                position = GlobalPosition.from_message(fresh)
            heard = self.link.last_heartbeat
            if heard is not None and heard > since and not self.armed():
                return RESULT_NO_CLIMB  # disarmed (heartbeats before the take-off are stale)
            if position is not None and position.relative_alt_m >= height:
                return int(MAV_RESULT_ACCEPTED)
        lifted = position is not None and position.relative_alt_m > AIRBORNE_HEIGHT
        return int(MAV_RESULT_ACCEPTED) if lifted else RESULT_NO_CLIMB


class PX4(Autopilot):
    """PX4: OFFBOARD obeys setpoints, entered only while they stream; custom_mode packs
    main << 16 | sub << 24."""

    name = "px4"
    mav_autopilot = mavlink.MAV_AUTOPILOT_PX4
    prestream = 1.0
    setpoint_timeout = ("COM_OF_LOSS_T", 1.0, "leaves OFFBOARD (COM_OBL_RC_ACT: hold, RTL, land)")
    #: PX4's "onboard" link mode streams some 440 messages a second (ATTITUDE at 100 Hz,
    #: HIGHRES_IMU, ATTITUDE_QUATERNION and GLOBAL_POSITION_INT at 50, ODOMETRY and
    #: LOCAL_POSITION_NED at 30, six more at 10 that nothing here reads); the attitude and
    #: local position stay in the tlog at 10 Hz.
    quieted: ClassVar[Mapping[int, float]] = {
        mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.0,
        mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: 0.0,
        mavlink.MAVLINK_MSG_ID_ODOMETRY: 0.0,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
        mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 0.0,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0.0,
        mavlink.MAVLINK_MSG_ID_ALTITUDE: 0.0,
        mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 0.0,
        mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 0.0,
        mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.0,
    }
    MAIN: ClassVar[dict[int, str]] = {
        1: "MANUAL",
        2: "ALTCTL",
        3: "POSCTL",
        4: "AUTO",
        5: "ACRO",
        6: "OFFBOARD",
        7: "STABILIZED",
    }
    AUTO_SUB: ClassVar[dict[int, str]] = {
        1: "READY",
        2: "TAKEOFF",
        3: "LOITER",
        4: "MISSION",
        5: "RTL",
        6: "LAND",
    }
    AUTO, OFFBOARD, LOITER = 4, 6, 3

    def mode_name(self, heartbeat: Message) -> str:
        main, sub = (heartbeat.custom_mode >> 16) & 0xFF, (heartbeat.custom_mode >> 24) & 0xFF
        name = self.MAIN.get(main, f"MAIN({main})")
        return f"{name}.{self.AUTO_SUB.get(sub, sub)}" if main == self.AUTO else name

    def in_offboard(self, heartbeat: Message) -> bool:
        return bool((heartbeat.custom_mode >> 16) & 0xFF == self.OFFBOARD)

    async def enter_offboard(self) -> int:
        return await self._set_custom_mode(self.OFFBOARD)

    async def hold(self) -> int:
        return await self._set_custom_mode(self.AUTO, self.LOITER)

    async def launch(self, altitude: float) -> int:
        """OFFBOARD while the setpoints stream: the setpoints themselves climb the vehicle
        (a NAV_TAKEOFF would leave it in AUTO.TAKEOFF, then AUTO.LOITER)."""
        return await self.enter_offboard()

    async def takeoff(self, altitude: float) -> int:
        """PX4 takes its take-off altitude from MIS_TAKEOFF_ALT (set first, as MAVSDK does)."""
        target = self.link.target_system
        if target is None:
            return -1
        echo = self.link.expect("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        self.link.send(
            self.link.mav.param_set_encode(
                target,
                mavlink.MAV_COMP_ID_AUTOPILOT1,
                b"MIS_TAKEOFF_ALT",
                altitude,
                mavlink.MAV_PARAM_TYPE_REAL32,
            )
        )
        await self.link.wait_expected(echo, 2.0)
        return await self.link.command(
            mavlink.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, math.nan
        )
