"""Telemetry messages built from the fleet state, one builder per message id.

Geodetic positions are computed for the whole fleet at once, at most once per physics step.
MAVLink units: lat/lon degE7, alt mm AMSL, local NED m, velocities cm/s or m/s as the
message defines, angles rad (heading in cdeg where the message says so).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from sim_vehicle import flavours as fl
from sim_vehicle.codec import MAV, Message
from sim_vehicle.fleet import CTL_ACC, CTL_IDLE, CTL_LAND, CTL_POS, CTL_VEL, Fleet
from sim_vehicle.world import CameraReport
from vehicle_link.frames import enu_to_geodetic, ned_of
from vehicle_link.mavlink_units import (
    UINT16_MAX,
    centiamps,
    centidegrees,
    centimetres_per_s,
    compass_degrees,
    degrees_e7,
    millimetres,
    millivolts,
    percent,
)
from vehicle_link.mission.schema import Origin

if TYPE_CHECKING:
    from sim_vehicle.vehicle import Vehicle

SENSORS = (
    1  # 3D gyro
    | 2  # 3D accel
    | 4  # 3D mag
    | 8  # absolute pressure
    | 32  # GPS
    | 1024  # angular rate control
    | 2048  # attitude stabilisation
    | 4096  # yaw position
    | 8192  # z/altitude control
    | 16384  # xy position control
    | 32768  # motor outputs
    | 1048576  # geofence
    | 2097152  # AHRS
    | 33554432  # battery
    | 268435456  # pre-arm check
)
#: Bits that stay unhealthy until the position estimate is ready.
NEEDS_POSITION = 32 | 16384 | 268435456

CAPABILITIES = (
    1 | 2 | 4 | 8 | 64 | 128 | 256 | 8192  # mission/param float, mission/command int,
)  # attitude, local/global setpoints, MAVLink 2
CAP_BYTEWISE, CAP_C_CAST = 16, 131072

LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4


class Geo:
    """Fleet-wide reported geodetic positions (with the model's position noise), recomputed
    lazily once per physics step."""

    def __init__(self, fleet: Fleet, origin: Origin) -> None:
        self.fleet, self.origin = fleet, origin
        self._tick = -1
        self.lat = self.lon = self.alt = np.zeros(fleet.n)
        self.home_lat, self.home_lon, self.home_alt = enu_to_geodetic(fleet.home, origin)

    def at(self, i: int) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL) of vehicle i now."""
        if self._tick != self.fleet.ticks:
            p = self.fleet.p
            sigma = self.fleet.model.position_noise
            if sigma > 0:  # the position estimate's error, new at every physics step
                p = p + self.fleet.rng.normal(0.0, sigma, p.shape)
            self.lat, self.lon, self.alt = enu_to_geodetic(p, self.origin)
            self._tick = self.fleet.ticks
        return float(self.lat[i]), float(self.lon[i]), float(self.alt[i])


def _ms(t: float) -> int:
    return int(t * 1000.0) & 0xFFFFFFFF


def _heading(fleet: Fleet, i: int) -> float:
    """Heading wrapped to [-π, π) rad."""
    return (float(fleet.heading[i]) + math.pi) % (2 * math.pi) - math.pi


def heartbeat(v: Vehicle, t: float) -> Message:
    status = 4 if v.armed else 3  # MAV_STATE_ACTIVE / STANDBY
    return MAV.heartbeat_encode(
        fl.MAV_TYPE_QUADROTOR,
        v.flavour.autopilot,
        v.flavour.base_mode(v.armed),
        v.mode,
        status,
    )


def sys_status(v: Vehicle, t: float) -> Message:
    f = v.fleet
    health = SENSORS if v.ready(t) else SENSORS & ~NEEDS_POSITION
    return MAV.sys_status_encode(
        SENSORS,
        SENSORS,
        health,
        100,
        millivolts(f.battery_volts()[v.i]),
        centiamps(f.current_amps()[v.i]),
        percent(f.battery_fraction()[v.i]),
        0,  # drop_rate_comm
        min(v.counters.bad + v.counters.unknown + v.counters.unsigned, UINT16_MAX),  # errors_comm
        0,
        0,
        0,
        0,
    )


def battery_status(v: Vehicle, t: float) -> Message:
    f, i = v.fleet, v.i
    volts = [UINT16_MAX] * 10
    volts[0] = millivolts(f.battery_volts()[i])
    return MAV.battery_status_encode(
        0,
        0,  # MAV_BATTERY_FUNCTION_UNKNOWN
        1,  # MAV_BATTERY_TYPE_LIPO
        32767,  # temperature unknown
        volts,
        centiamps(f.current_amps()[i]),
        int(f.consumed_mah[i]),
        -1,
        percent(f.battery_fraction()[i]),
    )


def gps_raw_int(v: Vehicle, t: float) -> Message:
    lat, lon, alt = v.geo.at(v.i)
    vel = v.fleet.v[v.i]
    ground = math.hypot(vel[0], vel[1])
    ready = v.ready(t)
    return MAV.gps_raw_int_encode(
        int(t * 1e6),
        3 if ready else 1,
        degrees_e7(lat),
        degrees_e7(lon),
        millimetres(alt),
        80 if ready else UINT16_MAX,
        120 if ready else UINT16_MAX,
        centimetres_per_s(ground),
        centidegrees(math.atan2(vel[0], vel[1])),  # course over ground
        12 if ready else 0,
    )


def global_position_int(v: Vehicle, t: float) -> Message:
    lat, lon, alt = v.geo.at(v.i)
    ned = ned_of(v.fleet.v[v.i])
    return MAV.global_position_int_encode(
        _ms(t),
        degrees_e7(lat),
        degrees_e7(lon),
        millimetres(alt),
        millimetres(v.fleet.height(v.i)),
        centimetres_per_s(ned[0]),
        centimetres_per_s(ned[1]),
        centimetres_per_s(ned[2]),
        centidegrees(v.fleet.heading[v.i]),
    )


def local_position_ned(v: Vehicle, t: float) -> Message:
    f, i = v.fleet, v.i
    return MAV.local_position_ned_encode(_ms(t), *ned_of(f.p[i] - f.home[i]), *ned_of(f.v[i]))


def attitude(v: Vehicle, t: float) -> Message:
    return MAV.attitude_encode(_ms(t), 0.0, 0.0, _heading(v.fleet, v.i), 0.0, 0.0, 0.0)


def vfr_hud(v: Vehicle, t: float) -> Message:
    f, i = v.fleet, v.i
    speed = float(math.hypot(f.v[i, 0], f.v[i, 1]))
    _, _, alt = v.geo.at(i)
    hdg = int(compass_degrees(f.heading[i]))
    return MAV.vfr_hud_encode(speed, speed, hdg, 50 if v.armed else 0, alt, float(f.v[i, 2]))


def extended_sys_state(v: Vehicle, t: float) -> Message:
    return MAV.extended_sys_state_encode(0, v.landed_state())


def home_position(v: Vehicle, t: float) -> Message | None:
    if not v.ready(t):
        return None
    g = v.geo
    return MAV.home_position_encode(
        degrees_e7(g.home_lat[v.i]),
        degrees_e7(g.home_lon[v.i]),
        millimetres(g.home_alt[v.i]),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        int(t * 1e6),
    )


def gps_global_origin(v: Vehicle, t: float) -> Message | None:
    if not v.ready(t):
        return None
    g = v.geo
    return MAV.gps_global_origin_encode(
        degrees_e7(g.home_lat[v.i]),
        degrees_e7(g.home_lon[v.i]),
        millimetres(g.home_alt[v.i]),
        int(t * 1e6),
    )


def autopilot_version(v: Vehicle, t: float) -> Message:
    caps = CAPABILITIES | (CAP_BYTEWISE if v.flavour.int_params_bytewise else CAP_C_CAST)
    return MAV.autopilot_version_encode(
        caps,
        v.flavour.flight_sw_version,
        0,
        0,
        0,
        [0] * 8,
        [0] * 8,
        [0] * 8,
        0,
        0,
        0x5157_0000 + v.sysid,
    )


def position_target_local_ned(v: Vehicle, t: float) -> Message | None:
    """Echo of the setpoint being flown, in the vehicle's local NED frame."""
    f, i = v.fleet, v.i
    ctl = int(f.ctl[i])
    if ctl == CTL_IDLE or not v.armed:
        return None
    ign_pos, ign_vel, ign_acc = 0b111, 0b111 << 3, 0b111 << 6
    mask = {
        CTL_POS: ign_acc if not f.acc_sp[i].any() else 0,
        CTL_LAND: ign_acc,
        CTL_VEL: ign_pos | (ign_acc if not f.acc_sp[i].any() else 0),
        CTL_ACC: ign_pos | ign_vel,
    }[ctl] | (1 << 11)
    pos, vel, acc = ned_of(f.target[i] - f.home[i]), ned_of(f.vel_sp[i]), ned_of(f.acc_sp[i])
    return MAV.position_target_local_ned_encode(
        _ms(t), 1, mask, *pos, *vel, *acc, _heading(f, i), 0.0
    )


BUILDERS: dict[int, Callable[[Vehicle, float], Message | None]] = {
    fl.HEARTBEAT: heartbeat,
    fl.SYS_STATUS: sys_status,
    fl.GPS_RAW_INT: gps_raw_int,
    fl.ATTITUDE: attitude,
    fl.LOCAL_POSITION_NED: local_position_ned,
    fl.GLOBAL_POSITION_INT: global_position_int,
    fl.GPS_GLOBAL_ORIGIN: gps_global_origin,
    fl.VFR_HUD: vfr_hud,
    fl.POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    fl.BATTERY_STATUS: battery_status,
    fl.AUTOPILOT_VERSION: autopilot_version,
    fl.EXTENDED_SYS_STATE: extended_sys_state,
    fl.HOME_POSITION: home_position,
}


def camera_tracking_geo_status(obs: CameraReport, origin: Origin, sigma_vel: float) -> Message:
    """CAMERA_TRACKING_GEO_STATUS (276) for one camera report (lat/lon degE7, alt m AMSL,
    accuracies 1σ in m and m/s, velocities NED m/s, hdg rad from north)."""
    lat, lon, alt = enu_to_geodetic(obs.measured[None, :], origin)
    vel = ned_of(obs.velocity)
    speed = math.hypot(vel[0], vel[1])
    hdg = math.atan2(vel[1], vel[0]) if speed > 0.1 else math.nan
    return MAV.camera_tracking_geo_status_encode(
        1,  # CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
        degrees_e7(lat[0]),
        degrees_e7(lon[0]),
        float(alt[0]),
        obs.sigma,
        math.nan,
        *vel,
        sigma_vel,
        obs.distance,
        hdg,
        math.nan,
        1,
    )
