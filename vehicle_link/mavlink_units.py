"""MAVLink's scaled integer fields <-> the mission's SI quantities, at the MAVLink edge.

MAVLink side: latitude / longitude degE7, altitude mm (AMSL, or above home for
relative_alt), velocity cm/s NED, heading cdeg from north (UINT16_MAX: unknown), HDOP x 100,
battery mV, cA and %; the HEARTBEAT's base_mode flag bits. Mission side: deg, m, m/s NED,
rad from north, V, A, fractions; the axes are swapped by `vehicle_link.frames`. Plain float
arithmetic, no numpy: these run for every message. The encoders truncate towards zero
(`int()`, as the emulator's telemetry does) except `degrees_e7_rounded` (the nearest, as
the agent's global setpoints are built).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_link.frames import enu_of

#: The largest uint16; as a field's value "unknown" (GLOBAL_POSITION_INT hdg, GPS_RAW_INT
#: eph and epv, BATTERY_STATUS cell voltages).
UINT16_MAX = 65535


# --- decode: MAVLink integers -> SI ---------------------------------------------------------
def degrees_of_e7(e7: int) -> float:
    """degE7 -> deg."""
    return e7 * 1e-7


def metres_of_mm(mm: int) -> float:
    """mm -> m."""
    return mm * 1e-3


def metres_per_s_of_cm(cm_s: int) -> float:
    """cm/s -> m/s."""
    return cm_s * 0.01


def radians_of_cdeg(cdeg: int) -> float:
    """Heading cdeg from north -> rad from north, NaN for UINT16_MAX (unknown)."""
    return math.nan if cdeg == UINT16_MAX else math.radians(cdeg * 0.01)


def hdop(eph: int) -> float | None:
    """GPS_RAW_INT eph (HDOP x 100) -> HDOP, None for UINT16_MAX (unknown)."""
    return None if eph == UINT16_MAX else eph / 100


def no_fix(lat_deg: float, lon_deg: float) -> bool:
    """lat = lon = 0: what an autopilot reports before its first fix."""
    return lat_deg == 0.0 and lon_deg == 0.0


@dataclass(frozen=True, slots=True)
class GlobalPosition:
    """One GLOBAL_POSITION_INT in SI: WGS-84 deg, m AMSL, m above home, NED m/s, rad from
    north (NaN: unknown)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float
    north_m_s: float
    east_m_s: float
    down_m_s: float
    heading_rad: float

    @classmethod
    def from_message(cls, msg: Any) -> GlobalPosition:
        """From a pymavlink GLOBAL_POSITION_INT."""
        return cls(
            degrees_of_e7(msg.lat),
            degrees_of_e7(msg.lon),
            metres_of_mm(msg.alt),
            metres_of_mm(msg.relative_alt),
            metres_per_s_of_cm(msg.vx),
            metres_per_s_of_cm(msg.vy),
            metres_per_s_of_cm(msg.vz),
            radians_of_cdeg(msg.hdg),
        )

    @property
    def velocity_enu(self) -> tuple[float, float, float]:
        """The velocity in the mission's axes (east, north, up), m/s."""
        return enu_of(self.north_m_s, self.east_m_s, self.down_m_s)


def is_armed(heartbeat: Any) -> bool:
    """Whether a HEARTBEAT's base_mode has MAV_MODE_FLAG_SAFETY_ARMED."""
    return bool(heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def has_custom_modes(heartbeat: Any) -> bool:
    """Whether a HEARTBEAT's base_mode has MAV_MODE_FLAG_CUSTOM_MODE_ENABLED."""
    return bool(heartbeat.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)


# --- encode: SI -> MAVLink integers ---------------------------------------------------------
def degrees_e7(deg: float) -> int:
    """deg -> degE7, truncated towards zero."""
    return int(deg * 1e7)


def degrees_e7_rounded(deg: float) -> int:
    """deg -> degE7, the nearest (ties to even)."""
    return round(deg * 1e7)


def millimetres(m: float) -> int:
    """m -> mm, truncated towards zero."""
    return int(m * 1000)


def centimetres_per_s(m_s: float) -> int:
    """m/s -> cm/s, truncated towards zero."""
    return int(m_s * 100)


def millivolts(volts: float) -> int:
    """V -> mV, truncated towards zero."""
    return int(volts * 1000)


def centiamps(amps: float) -> int:
    """A -> cA (10 mA), truncated towards zero."""
    return int(amps * 100)


def percent(fraction: float) -> int:
    """A fraction 0..1 -> %, truncated towards zero."""
    return int(fraction * 100)


def compass_degrees(heading_rad: float) -> float:
    """Heading rad from north -> deg from north, wrapped by % 360."""
    return math.degrees(heading_rad) % 360.0


def centidegrees(heading_rad: float) -> int:
    """Heading rad from north -> cdeg from north (`compass_degrees`), truncated."""
    return int(compass_degrees(heading_rad) * 100)
