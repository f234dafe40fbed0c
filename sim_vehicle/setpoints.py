"""Decoding of SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT into mission-frame setpoints.

Pure functions: a decoded message plus the vehicle's home, position and heading in, a
`Setpoint` (ENU, m, m/s, m/s^2) or a `Rejected` reason out. Local frames are relative to the
vehicle's own home (its EKF origin), as on a real autopilot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vehicle_link.frames import Array, body_to_ned, geodetic_to_enu, ned_to_enu
from vehicle_link.mavlink_units import degrees_of_e7
from vehicle_link.mission.schema import Origin

# type_mask bits (POSITION_TARGET_TYPEMASK).
IGNORE_POS = 0b111
IGNORE_VEL = 0b111 << 3
IGNORE_ACC = 0b111 << 6
FORCE_SET = 1 << 9
IGNORE_YAW = 1 << 10
IGNORE_YAW_RATE = 1 << 11

# MAV_FRAME values.
FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_LOCAL_OFFSET_NED = 7
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 9
FRAME_GLOBAL_TERRAIN_ALT_INT = 11
LOCAL_FRAMES = (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
GLOBAL_FRAMES = (
    FRAME_GLOBAL_INT,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_GLOBAL_TERRAIN_ALT_INT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
)


@dataclass(frozen=True)
class Setpoint:
    """Position (m), velocity (m/s), acceleration (m/s^2), all ENU mission frame, each None
    when ignored; yaw in rad from north (None = keep heading)."""

    position: Array | None
    velocity: Array | None
    acceleration: Array | None
    yaw: float | None

    @property
    def kind(self) -> str:
        return "+".join(
            name
            for name, part in (
                ("pos", self.position),
                ("vel", self.velocity),
                ("acc", self.acceleration),
            )
            if part is not None
        )


@dataclass(frozen=True)
class Rejected:
    """A setpoint the vehicle cannot follow; a real ArduCopter brakes to a hold."""

    reason: str


def _group(mask: int, bits: int) -> bool | None:
    """True: group used; False: ignored; None: partially ignored (unsupported)."""
    used = mask & bits
    if used == 0:
        return True
    if used == bits:
        return False
    return None


def _vec(msg: Any, names: tuple[str, str, str]) -> Array:
    return np.array([float(getattr(msg, n)) for n in names])


def decode(
    msg: Any, home: Array, position: Array, heading: float, origin: Origin
) -> Setpoint | Rejected:
    """Decode a SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT message."""
    mask = int(msg.type_mask)
    if mask & FORCE_SET:
        return Rejected("force setpoints are not supported")
    use = [_group(mask, b) for b in (IGNORE_POS, IGNORE_VEL, IGNORE_ACC)]
    if None in use:
        return Rejected(f"unsupported type_mask {mask:#06x} (partial axis groups)")
    use_pos, use_vel, use_acc = (bool(u) for u in use)
    if not (use_pos or use_vel or use_acc):
        return Rejected(f"type_mask {mask:#06x} ignores position, velocity and acceleration")
    if use_pos and use_acc and not use_vel:
        return Rejected(f"unsupported type_mask {mask:#06x} (position+acceleration)")
    frame = int(msg.coordinate_frame)
    is_global = msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"
    if (frame not in GLOBAL_FRAMES) if is_global else (frame not in LOCAL_FRAMES):
        return Rejected(f"unsupported coordinate frame {frame}")
    pos_names = ("lat_int", "lon_int", "alt") if is_global else ("x", "y", "z")
    fields = [
        *(pos_names if use_pos else ()),
        *(("vx", "vy", "vz") if use_vel else ()),
        *(("afx", "afy", "afz") if use_acc else ()),
    ]
    if not all(math.isfinite(float(getattr(msg, f))) for f in fields):
        return Rejected("non-finite field")
    yaw: float | None = None
    if not mask & IGNORE_YAW:
        yaw_value = float(msg.yaw)
        if not math.isfinite(yaw_value):
            return Rejected("non-finite yaw")
        yaw = yaw_value
    body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)

    def to_enu(ned: Array) -> Array:
        return ned_to_enu(body_to_ned(ned, heading) if body else ned)

    pos = vel = acc = None
    if use_pos:
        if is_global:
            lat, lon = degrees_of_e7(msg.lat_int), degrees_of_e7(msg.lon_int)
            alt = float(msg.alt)
            if frame in (FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_RELATIVE_ALT):
                alt += float(home[2]) + origin.alt
            elif frame == FRAME_GLOBAL_TERRAIN_ALT_INT:
                alt += origin.alt
            pos = geodetic_to_enu(lat, lon, alt, origin)
        else:
            offset = to_enu(_vec(msg, ("x", "y", "z")))
            pos = (home if frame == FRAME_LOCAL_NED else position) + offset
    if use_vel:
        vel = to_enu(_vec(msg, ("vx", "vy", "vz")))
    if use_acc:
        acc = to_enu(_vec(msg, ("afx", "afy", "afz")))
    return Setpoint(pos, vel, acc, yaw)
