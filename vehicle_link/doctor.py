"""`swarm doctor`'s checks: pure functions from what a vehicle link and the bus delivered
(`VehicleProbe`, `BusProbe`) to pass / warn / fail rows (`Check`). The I/O that fills the
probes is `vehicle_link.doctor_command`; nothing here sends or waits.

Per vehicle: the autopilot's heartbeat; its type and version (AUTOPILOT_VERSION); the
telemetry the agent needs at the rate it needs it (GLOBAL_POSITION_INT, SYS_STATUS); the
setpoint mode (ArduPilot GUIDED, PX4 OFFBOARD) in the vehicle type's mode map; the failsafe
parameters as read back; the mission's gains against the autopilot's velocity response; the
GPS fix and the position estimate; MAVLink 2 signing. For the
bus: the session, the ground station's presence token, and the clock offsets of the ground
station's formation commands and of the agents' states against the local clock.
"""

from __future__ import annotations

import json
import math
import statistics
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_link.autopilot import (
    PX4,
    ArduPilot,
    Autopilot,
    UnsupportedAutopilotError,
    result_name,
)
from vehicle_link.control import AUTOPILOT_POSITION_GAIN
from vehicle_link.laws.formation import LOOP_DELAY_LIMIT
from vehicle_link.mavlink_io import RESULT_TIMEOUT, LinkConfig, Message
from vehicle_link.mavlink_units import has_custom_modes, hdop, is_armed
from vehicle_link.mission.profiles import FITTED, PROFILES


class Status(StrEnum):
    PASS = "pass"
    WARN = "warn"
    FAIL = "fail"


#: The vehicle column of the bus rows.
BUS = "bus"


@dataclass(frozen=True)
class Check:
    """One row: who (a vehicle id, or BUS), which check, the verdict, why; `value` is the
    measured number or parameter where there is one (for --json)."""

    vehicle: int | str
    name: str
    status: Status
    detail: str
    value: float | None = None


@dataclass(frozen=True)
class Needs:
    """What the agent needs of a vehicle: message name -> Hz (the streams it asks for),
    its control rate (Hz), its command timeout t_cmd (s) and the MAVLink system id of its
    links (the ground station an ArduPilot GCS failsafe must watch); the mission's
    formation as flown: its sphere loop's radial stiffness K (1/s, `flown_gains`), the
    vehicle profile it names (`[vehicle] profile`) and the reach of its anchored setpoints
    (m, `[vehicle] anchor`; None: velocity setpoints alone)."""

    rates: Mapping[str, float]
    control_rate: float
    t_cmd: float
    sysid: int = LinkConfig.source_system
    stiffness: float = 0.0
    vehicle_profile: str = "point-mass"
    anchor: float | None = None


@dataclass
class VehicleProbe:
    """What one vehicle link delivered. `commands`: MAV_RESULT of every COMMAND_LONG the
        doctor sent, by what it was for (RESULT_TIMEOUT: no COMMAND_ACK); `stream_results`:
        the SET_MESSAGE_INTERVAL result per message name (`streams_asked` False: not asked for,
    commands went unanswered); `rates`: measured Hz over `window` s
        (None: fewer than two arrived); `params`: name -> (wire value, MAV_PARAM_TYPE), None if
        not read back; `heartbeat_signed`: the heartbeat came signed on the wire,
        `signature_verified`: and its signature checked against our key."""

    vehicle_id: int
    url: str
    key_given: bool = False
    open_error: str | None = None
    heartbeat: Message | None = None
    sysid: int | None = None
    waited: float = 0.0
    heartbeat_signed: bool = False
    signature_verified: bool = False
    bad_frames: int = 0
    version: Message | None = None
    commands: dict[str, int] = field(default_factory=dict)
    streams_asked: bool = False
    stream_results: dict[str, int] = field(default_factory=dict)
    rates: dict[str, float | None] = field(default_factory=dict)
    window: float = 0.0
    params: dict[str, tuple[float, int] | None] = field(default_factory=dict)
    gps: Message | None = None
    estimator: Message | None = None  # EKF_STATUS_REPORT (ArduPilot) or ESTIMATOR_STATUS
    sys_status: Message | None = None

    @property
    def commands_answered(self) -> bool:
        return any(result != RESULT_TIMEOUT for result in self.commands.values())


@dataclass
class BusProbe:
    """What the bus delivered in `window` s. offsets: message t minus the local clock at its
    arrival, ms (the transport delay included); states by vehicle id."""

    endpoints: tuple[str, ...]
    error: str | None = None
    routers: int = 0
    peers: int = 0
    gcs_present: bool = False
    command_offsets: list[float] = field(default_factory=list)
    state_offsets: dict[int, list[float]] = field(default_factory=dict)
    window: float = 0.0


# --- thresholds ----------------------------------------------------------------------------
#: A stream counts as at rate from this fraction of the rate asked for (arrival jitter).
RATE_TOLERANCE = 0.9
#: Below this fraction of the rate asked for, GLOBAL_POSITION_INT fails (the sphere law
#: closes its loop on it).
RATE_FAIL = 0.5
#: GUID_TIMEOUT is risky above this many t_cmd: when the agent stops, the vehicle keeps
#: flying its last velocity for GUID_TIMEOUT s, while the agent itself holds after t_cmd.
#: (ArduCopter's default, 3 s, is exactly 3 t_cmd with the agent's 1 s.)
SETPOINT_TIMEOUT_FACTOR = 3.0
#: ... and also risky below this many control periods: the vehicle would brake between two
#: setpoints.
SETPOINT_TIMEOUT_PERIODS = 3.0
#: PX4's offboard-loss timeout above which the doctor warns (s).
OFFBOARD_LOSS_MAX = 1.0
#: A clock offset warns from this many ms; it fails from half the agent's t_cmd.
CLOCK_WARN_MS = 100.0

#: The failsafe parameters read back, one row each, under every name the firmware may give
#: it (the newer first): ArduPilot's newer firmware (e.g. 4.8.0-dev) names SYSID_MYGCS
#: MAV_GCS_SYSID (and SYSID_THISMAV MAV_SYSID).
FAILSAFE_PARAMS: dict[str, tuple[tuple[str, ...], ...]] = {
    ArduPilot.name: (("GUID_TIMEOUT",), ("FS_GCS_ENABLE",), ("MAV_GCS_SYSID", "SYSID_MYGCS")),
    PX4.name: (("COM_OF_LOSS_T",), ("COM_OBL_RC_ACT",)),
}
#: The position loop gain (1/s) an autopilot flies a position setpoint with (anchored
#: setpoints, `[vehicle] anchor`).
POSITION_GAIN_PARAM: dict[str, str] = {PX4.name: "MPC_XY_P"}
#: The names of ArduPilot's GCS system id (MAV_GCS_SYSID, SYSID_MYGCS).
GCS_SYSID_PARAMS = FAILSAFE_PARAMS[ArduPilot.name][2]
#: The estimator report each autopilot sends (asked for with MAV_CMD_REQUEST_MESSAGE).
ESTIMATOR_MESSAGE: dict[str, tuple[str, int]] = {
    ArduPilot.name: ("EKF_STATUS_REPORT", mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT),
    PX4.name: ("ESTIMATOR_STATUS", mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS),
}

FS_GCS_ACTIONS = {
    0: "disabled",
    1: "RTL",
    2: "continue mission in AUTO, else RTL",
    3: "SmartRTL or RTL",
    4: "SmartRTL or land",
    5: "land",
    6: "auto DO_LAND_START or RTL",
    7: "brake or land",
}
OFFBOARD_LOSS_ACTIONS = {
    0: "position mode",
    1: "altitude mode",
    2: "manual mode",
    3: "return",
    4: "land",
    5: "hold",
    6: "terminate",
    7: "disarm",
}
#: The only COM_OBL_RC_ACT values that keep each vehicle where it is (land, hold); the
#: others hand it to a pilot, drop it or return it.
SAFE_OFFBOARD_LOSS = {4, 5}
#: COM_OBL_RC_ACT values that need RC (the manual modes): without it PX4 returns instead.
RC_OFFBOARD_LOSS = {0, 1, 2}
OFFBOARD_LOSS_RETURN = 3
#: What PX4's return does to a formation.
PX4_RETURN = "every vehicle climbs to RTL_RETURN_ALT (30 m by default) and flies to its own home"

_CAP_SET_POSITION_TARGET_LOCAL_NED = mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
_CAP_MAVLINK2 = mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
_CAP_BYTEWISE = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
_CAP_C_CAST = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST

#: Estimator flags the agent needs (attitude, horizontal velocity, absolute position) and
#: flags that make the estimate unusable; EKF_STATUS_REPORT and ESTIMATOR_STATUS share them.
_ESTIMATE_NEEDED = {
    1: "attitude",
    2: "horizontal velocity",
    16: "absolute horizontal position",
    32: "absolute vertical position",
}
_EKF_BAD = {128: "constant position mode", 1024: "uninitialised", 32768: "GPS glitching"}
#: ESTIMATOR_STATUS (common.xml ESTIMATOR_STATUS_FLAGS): only these two mean trouble. PX4
#: also sets ESTIMATOR_CONST_POS_MODE (128) at rest with a good absolute position (1023,
#: every flag up to PRED_POS_HORIZ_ABS); without a position the needed flags are missing.
_ESTIMATOR_BAD = {1024: "GPS glitch", 2048: "accelerometer error"}
#: SYS_STATUS sensors that say whether the position estimate is ready.
_HEALTH_BITS = {
    mavlink.MAV_SYS_STATUS_AHRS: "AHRS",
    mavlink.MAV_SYS_STATUS_SENSOR_GPS: "GPS",
    mavlink.MAV_SYS_STATUS_PREARM_CHECK: "pre-arm checks",
}
_FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2D fix", 3: "3D fix", 4: "DGPS", 5: "RTK float"}
_FIX_NAMES |= {6: "RTK fixed", 7: "static", 8: "PPP"}
_VERSION_TYPES = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}


# --- small pure helpers --------------------------------------------------------------------
def profile_of(heartbeat: Message) -> type[Autopilot] | None:
    """The agent's autopilot profile for a heartbeat, None if it has none."""
    try:
        return Autopilot.for_heartbeat(heartbeat)
    except UnsupportedAutopilotError:
        return None


def mav_type_name(mav_type: int) -> str:
    entry = mavlink.enums["MAV_TYPE"].get(mav_type)
    return str(entry.name).removeprefix("MAV_TYPE_") if entry is not None else f"type {mav_type}"


def version_text(flight_sw_version: int) -> str:
    """AUTOPILOT_VERSION.flight_sw_version as major.minor.patch and its release type."""
    major, minor = flight_sw_version >> 24 & 0xFF, flight_sw_version >> 16 & 0xFF
    patch, kind = flight_sw_version >> 8 & 0xFF, flight_sw_version & 0xFF
    return f"{major}.{minor}.{patch} {_VERSION_TYPES.get(kind, f'type {kind}')}"


def params_bytewise(profile: type[Autopilot], version: Message | None) -> bool:
    """Whether integer parameters come bit-cast into PARAM_VALUE's float (PX4) rather than
    converted (ArduPilot): AUTOPILOT_VERSION says so; without it, as QGroundControl guesses."""
    if version is not None:
        if version.capabilities & _CAP_BYTEWISE:
            return True
        if version.capabilities & _CAP_C_CAST:
            return False
    return profile is PX4


def param_value(wire: float, param_type: int, bytewise: bool) -> float:
    """A PARAM_VALUE's value: integer types bit-cast back when the autopilot encodes
    bytewise (MAV_PARAM_TYPE_UINT8..INT32 = 1..6)."""
    if not bytewise or not 1 <= param_type <= 6:
        return float(wire)
    raw = struct.pack("<f", wire)
    code = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}[param_type]
    return float(struct.unpack_from(code, raw)[0])


def measured_rate(times: Sequence[float]) -> float | None:
    """Hz from arrival times (s): intervals over the span, None with fewer than two."""
    if len(times) < 2 or times[-1] <= times[0]:
        return None
    return (len(times) - 1) / (times[-1] - times[0])


def _flags(value: int, names: Mapping[int, str]) -> list[str]:
    return [name for bit, name in names.items() if value & bit]


# --- the per-vehicle checks ----------------------------------------------------------------
def check_heartbeat(p: VehicleProbe) -> Check:
    v = p.vehicle_id
    if p.open_error is not None:
        return Check(v, "heartbeat", Status.FAIL, f"{p.url}: cannot connect: {p.open_error}")
    hb = p.heartbeat
    if hb is None:
        why = f"no autopilot heartbeat on {p.url} in {p.waited:g} s"
        if p.bad_frames:
            why += f" ({p.bad_frames} bad or unverifiable frames)"
        return Check(v, "heartbeat", Status.FAIL, why)
    armed = is_armed(hb)
    mode = mavutil.mode_string_v10(hb)
    detail = (
        f"{p.url}: sysid {p.sysid}, {mav_type_name(hb.type)}, mode {mode}, "
        f"{'ARMED' if armed else 'disarmed'}"
    )
    if armed:
        return Check(v, "heartbeat", Status.WARN, detail + ": armed before the agents start")
    return Check(v, "heartbeat", Status.PASS, detail)


def check_autopilot(p: VehicleProbe) -> Check:
    hb, v = p.heartbeat, p.vehicle_id
    assert hb is not None
    profile = profile_of(hb)
    if profile is None:
        entry = mavlink.enums["MAV_AUTOPILOT"].get(hb.autopilot)
        name = entry.name if entry is not None else f"MAV_AUTOPILOT {hb.autopilot}"
        known = ", ".join(sorted(Autopilot.registry))
        return Check(v, "autopilot", Status.FAIL, f"{name}: the agent knows {known}")
    if p.version is None:
        result = p.commands.get("AUTOPILOT_VERSION", RESULT_TIMEOUT)
        if result == RESULT_TIMEOUT:
            return Check(
                v,
                "autopilot",
                Status.FAIL,
                f"{profile.name}: no COMMAND_ACK to "
                "MAV_CMD_REQUEST_MESSAGE: the agent could not command it",
            )
        why = result_name(result)
        return Check(v, "autopilot", Status.WARN, f"{profile.name}, version not reported ({why})")
    caps = p.version.capabilities
    detail = f"{profile.name} {version_text(p.version.flight_sw_version)}"
    missing = [
        name
        for bit, name in (
            (_CAP_SET_POSITION_TARGET_LOCAL_NED, "SET_POSITION_TARGET_LOCAL_NED"),
            (_CAP_MAVLINK2, "MAVLink 2"),
        )
        if not caps & bit
    ]
    if missing:
        return Check(v, "autopilot", Status.WARN, f"{detail}; no {', '.join(missing)} capability")
    return Check(v, "autopilot", Status.PASS, detail, float(p.version.flight_sw_version))


def check_stream(p: VehicleProbe, name: str, needed: float, essential: bool) -> Check:
    """A stream measured at >= RATE_TOLERANCE of the rate asked for passes; GLOBAL_POSITION_INT
    (`essential`) fails below RATE_FAIL of it, any stream fails when nothing came."""
    v, check = p.vehicle_id, f"{name} rate"
    rate = p.rates.get(name)
    asked = p.stream_results.get(name)
    if not p.streams_asked:
        how = "; not asked for (commands unanswered)"
    else:
        how = "" if asked is None else f"; SET_MESSAGE_INTERVAL: {result_name(asked)}"
    if rate is None:
        return Check(v, check, Status.FAIL, f"not streaming in {p.window:g} s{how}")
    detail = f"{rate:.1f} Hz over {p.window:g} s (the agent needs {needed:g} Hz){how}"
    if rate >= RATE_TOLERANCE * needed:
        return Check(v, check, Status.PASS, detail, rate)
    if essential and rate < RATE_FAIL * needed:
        return Check(v, check, Status.FAIL, detail, rate)
    return Check(v, check, Status.WARN, detail, rate)


def check_offboard_mode(p: VehicleProbe) -> Check:
    """The setpoint mode is in the vehicle's mode map (by its MAV_TYPE for ArduPilot) under
    the number the agent's profile switches to. Nothing is switched."""
    hb, v = p.heartbeat, p.vehicle_id
    assert hb is not None
    profile = profile_of(hb)
    if profile is ArduPilot:
        mode_name, ours = "GUIDED", ArduPilot.GUIDED
        by_number = mavutil.mode_mapping_bynumber(hb.type)
        if by_number is None:
            return Check(
                v, "GUIDED mode", Status.WARN, f"no ArduPilot mode map for {mav_type_name(hb.type)}"
            )
        numbers = [n for n, name in by_number.items() if name == mode_name]
    elif profile is PX4:
        mode_name, ours = "OFFBOARD", PX4.OFFBOARD
        numbers = [mavutil.px4_map[mode_name][1]]
    else:
        return Check(v, "offboard mode", Status.FAIL, "no profile for this autopilot")
    check = f"{mode_name} mode"
    if not has_custom_modes(hb):
        return Check(v, check, Status.WARN, "the heartbeat reports no custom modes")
    if not numbers:
        return Check(v, check, Status.FAIL, f"not a mode of a {mav_type_name(hb.type)}")
    if ours not in numbers:
        return Check(
            v,
            check,
            Status.FAIL,
            f"mode {numbers[0]} on a {mav_type_name(hb.type)}, the agent switches to {ours}",
        )
    return Check(v, check, Status.PASS, f"available as custom mode {ours} (not switched)")


def judge_param(name: str, value: float, needs: Needs) -> tuple[Status, str]:
    """The verdict on one failsafe parameter's value."""
    period = 1.0 / needs.control_rate
    if name in ("GUID_TIMEOUT", "COM_OF_LOSS_T"):
        shown = f"{value:g} s"
        if not math.isfinite(value):
            return Status.WARN, f"{shown}: not a number"
        if value < SETPOINT_TIMEOUT_PERIODS * period:
            return Status.WARN, (
                f"{shown}: under {SETPOINT_TIMEOUT_PERIODS:g} setpoint periods "
                f"({period * 1e3:.0f} ms): the vehicle gives up between setpoints"
            )
        limit = (
            SETPOINT_TIMEOUT_FACTOR * needs.t_cmd if name == "GUID_TIMEOUT" else OFFBOARD_LOSS_MAX
        )
        if value > limit:
            return Status.WARN, (
                f"{shown}: over {limit:g} s (agent t_cmd {needs.t_cmd:g} s): a stopped agent "
                f"leaves the vehicle on its last velocity for {value:g} s"
            )
        return Status.PASS, shown
    action = int(value) if math.isfinite(value) else -1
    if name == "FS_GCS_ENABLE":
        what = FS_GCS_ACTIONS.get(action, "unknown action")
        if action == 0:
            return Status.WARN, f"0 ({what}): losing the agent's link triggers nothing"
        return (Status.PASS if action in FS_GCS_ACTIONS else Status.WARN), f"{action} ({what})"
    if name == "COM_OBL_RC_ACT":
        shown = f"{action} ({OFFBOARD_LOSS_ACTIONS.get(action, 'unknown action')}) on offboard loss"
        if action in RC_OFFBOARD_LOSS:
            shown += f"; without RC PX4 returns instead: {PX4_RETURN}"
        elif action == OFFBOARD_LOSS_RETURN:
            shown += f": {PX4_RETURN}"
        return (Status.PASS if action in SAFE_OFFBOARD_LOSS else Status.WARN), shown
    if name in GCS_SYSID_PARAMS:
        if action != needs.sysid:
            return Status.WARN, (
                f"{value:g}, not the agent's system id {needs.sysid}: the GCS failsafe "
                "(FS_GCS_ENABLE) watches another ground station's heartbeats, so losing the "
                "agent triggers nothing"
            )
        return Status.PASS, f"{action} (the agent's system id)"
    return Status.PASS, f"{value:g}"


def check_params(p: VehicleProbe, needs: Needs) -> list[Check]:
    hb = p.heartbeat
    assert hb is not None
    profile = profile_of(hb)
    if profile is None:
        return []
    bytewise = params_bytewise(profile, p.version)
    rows = []
    for names in FAILSAFE_PARAMS.get(profile.name, ()):
        found = [(name, read) for name in names if (read := p.params.get(name)) is not None]
        if not found:
            shown = " / ".join(names)
            rows.append(Check(p.vehicle_id, shown, Status.WARN, "not read back (no PARAM_VALUE)"))
            continue
        name, read = found[0]
        value = param_value(read[0], read[1], bytewise)
        status, detail = judge_param(name, value, needs)
        rows.append(Check(p.vehicle_id, name, status, detail, value))
    return rows


def check_response(p: VehicleProbe, needs: Needs) -> Check:
    """The mission's sphere loop against the velocity response measured on this autopilot's
    SITL (its vehicle profile, `profiles.FITTED`): K·(T + 2 d) <= LOOP_DELAY_LIMIT with the
    autopilot's dead time d, else the formation rings. A warning, not a failure: an
    emulated vehicle of that flavour (which answers as the mission's profile says) looks
    the same from here."""
    hb = p.heartbeat
    assert hb is not None
    profile = profile_of(hb)
    if profile is None or profile.name not in FITTED:
        return Check(p.vehicle_id, "velocity response", Status.PASS, "no measured response")
    fitted = FITTED[profile.name]
    d = PROFILES[fitted]["response_delay"]
    loop = needs.stiffness * (1.0 / needs.control_rate + 2.0 * d)
    measured = f"{profile.name} answers a velocity setpoint {d:g} s late (profile {fitted})"
    if loop > LOOP_DELAY_LIMIT + 1e-9:
        return Check(
            p.vehicle_id,
            "velocity response",
            Status.WARN,
            f"{measured}: the mission's sphere loop K·(T + 2d) = {needs.stiffness:.3g} 1/s · "
            f"({1.0 / needs.control_rate:g} + 2·{d:g}) s = {loop:.3g} > {LOOP_DELAY_LIMIT:g} "
            f"rings on it (closest approach 0.18 m seen on ArduCopter SITL); set [vehicle] "
            f'profile = "{fitted}" (gains fitted to it)',
            loop,
        )
    other = needs.vehicle_profile not in ("point-mass", fitted)
    detail = f"{measured}: K·(T + 2d) = {loop:.3g} <= {LOOP_DELAY_LIMIT:g}"
    if other:
        detail += f"; the mission's profile {needs.vehicle_profile} models another autopilot"
    return Check(
        p.vehicle_id, "velocity response", Status.WARN if other else Status.PASS, detail, loop
    )


def check_anchor(p: VehicleProbe, needs: Needs) -> Check | None:
    """Anchored setpoints against the autopilot's position loop: the agent keeps what the
    vehicle flies on them, setpoint + K·(reference - position), within the envelope for K =
    AUTOPILOT_POSITION_GAIN; a stiffer loop flies up to K·anchor m/s off the setpoint.
    None where the mission sends velocity setpoints alone."""
    if needs.anchor is None:
        return None
    hb = p.heartbeat
    assert hb is not None
    profile = profile_of(hb)
    row = "anchored setpoints"
    if profile is None or profile.name not in POSITION_GAIN_PARAM:
        return Check(
            p.vehicle_id, row, Status.WARN,
            f"anchor {needs.anchor:g} m: fitted to PX4's position loop, not measured on this "
            "autopilot",
        )  # fmt: skip
    name = POSITION_GAIN_PARAM[profile.name]
    read = p.params.get(name)
    if read is None:
        return Check(p.vehicle_id, row, Status.WARN, f"{name} not read back (no PARAM_VALUE)")
    gain = param_value(read[0], read[1], params_bytewise(profile, p.version))
    if not gain <= AUTOPILOT_POSITION_GAIN + 1e-6:
        return Check(
            p.vehicle_id, row, Status.WARN,
            f"{name} {gain:g} 1/s: stiffer than the {AUTOPILOT_POSITION_GAIN:g} 1/s the agent "
            f"checks anchored setpoints against (the vehicle flies up to {gain * needs.anchor:.2g}"
            " m/s off its enveloped setpoint); lower it or the mission's [vehicle] anchor",
            gain,
        )  # fmt: skip
    return Check(
        p.vehicle_id, row, Status.PASS,
        f"{name} {gain:g} 1/s <= {AUTOPILOT_POSITION_GAIN:g} 1/s, anchor {needs.anchor:g} m",
        gain,
    )  # fmt: skip


def check_gps(p: VehicleProbe) -> Check:
    v, gps = p.vehicle_id, p.gps
    if gps is None:
        return Check(v, "GPS fix", Status.WARN, "not reported (no GPS_RAW_INT)")
    fix = int(gps.fix_type)
    what = _FIX_NAMES.get(fix, f"fix_type {fix}")
    sats = "" if gps.satellites_visible == 255 else f", {gps.satellites_visible} satellites"
    dop = hdop(gps.eph)
    dop_text = "" if dop is None else f", HDOP {dop:.2f}"
    status = Status.PASS if fix >= 3 else Status.FAIL
    return Check(v, "GPS fix", status, f"{what}{sats}{dop_text}", float(fix))


def check_estimate(p: VehicleProbe) -> Check:
    """Position estimate ready: from EKF_STATUS_REPORT / ESTIMATOR_STATUS flags where the
    autopilot sends them, else from SYS_STATUS sensor health (AHRS, GPS, pre-arm)."""
    v, est, name = p.vehicle_id, p.estimator, "position estimate"
    if est is not None:
        kind = est.get_type()
        bad_names = _EKF_BAD if kind == "EKF_STATUS_REPORT" else _ESTIMATOR_BAD
        missing = [n for bit, n in _ESTIMATE_NEEDED.items() if not est.flags & bit]
        bad = _flags(est.flags, bad_names)
        if missing or bad:
            why = ", ".join([*(f"no {n}" for n in missing), *bad])
            return Check(v, name, Status.FAIL, f"{kind}: {why}", float(est.flags))
        return Check(v, name, Status.PASS, f"{kind} flags 0x{est.flags:04x}", float(est.flags))
    s = p.sys_status
    if s is not None:
        watched = {
            bit: n
            for bit, n in _HEALTH_BITS.items()
            if s.onboard_control_sensors_present & bit and s.onboard_control_sensors_enabled & bit
        }
        if watched:
            sick = [n for bit, n in watched.items() if not s.onboard_control_sensors_health & bit]
            if sick:
                return Check(v, name, Status.FAIL, f"SYS_STATUS: {', '.join(sick)} not healthy")
            return Check(v, name, Status.PASS, f"SYS_STATUS: {', '.join(watched.values())} healthy")
    return Check(
        v,
        name,
        Status.WARN,
        "not reported (no EKF_STATUS_REPORT, ESTIMATOR_STATUS or SYS_STATUS health)",
    )


def check_signing(p: VehicleProbe) -> Check | None:
    """With a key: the replies must come signed with it. Without: warn when commands go
    unanswered (a vehicle that requires signing ignores unsigned commands)."""
    v, name = p.vehicle_id, "signing"
    answered = p.commands_answered
    if p.key_given:
        if p.heartbeat is None:
            if not p.bad_frames:
                return None
            return Check(
                v,
                name,
                Status.FAIL,
                f"{p.bad_frames} frames failed the signature "
                "check: the vehicle signs with another key, or not at all",
            )
        if not p.signature_verified:
            return Check(v, name, Status.FAIL, "replies not signed with the key")
        if not answered:
            return Check(v, name, Status.FAIL, "replies signed with the key, commands unanswered")
        return Check(v, name, Status.PASS, "replies signed with the key; signed commands answered")
    if p.heartbeat is None:
        return None
    if answered:
        if p.heartbeat_signed:
            return Check(
                v,
                name,
                Status.WARN,
                "the vehicle signs its messages but obeys unsigned commands (signing not enforced)",
            )
        return Check(v, name, Status.PASS, "unsigned link (no --signing-key); commands answered")
    if p.heartbeat_signed:
        return Check(
            v,
            name,
            Status.WARN,
            "the vehicle signs and ignores unsigned commands: give --signing-key",
        )
    return Check(
        v,
        name,
        Status.WARN,
        "commands time out: the vehicle may require signed commands (--signing-key)",
    )


def vehicle_checks(p: VehicleProbe, needs: Needs) -> list[Check]:
    """Every row of one vehicle, in table order."""
    rows = [check_heartbeat(p)]
    if p.heartbeat is not None:
        rows.append(check_autopilot(p))
        if profile_of(p.heartbeat) is not None:
            for index, (stream, hz) in enumerate(needs.rates.items()):
                rows.append(check_stream(p, stream, hz, essential=index == 0))
            rows.append(check_offboard_mode(p))
            rows.extend(check_params(p, needs))
            rows.append(check_response(p, needs))
            anchored = check_anchor(p, needs)
            if anchored is not None:
                rows.append(anchored)
            rows.append(check_gps(p))
            rows.append(check_estimate(p))
    signing = check_signing(p)
    if signing is not None:
        rows.append(signing)
    return rows


# --- the bus -------------------------------------------------------------------------------
def judge_offset(offset_ms: float, t_cmd: float) -> Status:
    if abs(offset_ms) >= t_cmd * 1e3 / 2:
        return Status.FAIL
    return Status.WARN if abs(offset_ms) >= CLOCK_WARN_MS else Status.PASS


def bus_checks(b: BusProbe | None, mission: str, t_cmd: float) -> list[Check]:
    if b is None:
        return [Check(BUS, "session", Status.WARN, "not checked: give --zenoh-connect EP")]
    where = ", ".join(b.endpoints) or "no endpoint"
    if b.error is not None:
        return [Check(BUS, "session", Status.FAIL, f"{where}: {b.error}")]
    if not b.routers + b.peers:
        return [Check(BUS, "session", Status.FAIL, f"{where}: open, but no router or peer")]
    rows = [Check(BUS, "session", Status.PASS, f"{where}: {b.routers} routers, {b.peers} peers")]
    if b.gcs_present:
        rows.append(Check(BUS, "gcs presence", Status.PASS, f"mission {mission}: present"))
    else:
        rows.append(
            Check(
                BUS,
                "gcs presence",
                Status.FAIL,
                f"mission {mission}: no ground station presence token in {b.window:g} s",
            )
        )
    if b.command_offsets:
        off = statistics.median(b.command_offsets)
        rows.append(
            Check(
                BUS,
                "gcs clock",
                judge_offset(off, t_cmd),
                f"formation commands: {off:+.0f} ms ({len(b.command_offsets)} in {b.window:g} s)",
                off,
            )
        )
    else:
        rows.append(Check(BUS, "gcs clock", Status.WARN, f"no formation command in {b.window:g} s"))
    medians = {vid: statistics.median(o) for vid, o in sorted(b.state_offsets.items()) if o}
    if medians:
        worst = max(medians, key=lambda vid: abs(medians[vid]))
        shown = ", ".join(f"{vid}: {off:+.0f} ms" for vid, off in medians.items())
        rows.append(
            Check(
                BUS,
                "agent clocks",
                judge_offset(medians[worst], t_cmd),
                f"vehicle states, {shown}",
                medians[worst],
            )
        )
    else:
        rows.append(
            Check(
                BUS,
                "agent clocks",
                Status.WARN,
                f"no agent state in {b.window:g} s (agents not started yet?)",
            )
        )
    return rows


# --- the outcome ---------------------------------------------------------------------------
def exit_status(checks: Iterable[Check]) -> int:
    """0 if nothing failed, 1 otherwise."""
    return 1 if any(c.status is Status.FAIL for c in checks) else 0


def counts(checks: Iterable[Check]) -> dict[str, int]:
    listed = list(checks)
    return {s.value: sum(c.status is s for c in listed) for s in Status}


def report(checks: Sequence[Check], mission: str, urls: Mapping[int, str]) -> dict[str, Any]:
    """The --json document."""
    return {
        "mission": mission,
        "exit": exit_status(checks),
        "counts": counts(checks),
        "vehicles": {str(vid): url for vid, url in urls.items()},
        "checks": [
            {
                "vehicle": c.vehicle,
                "check": c.name,
                "status": c.status.value,
                "detail": c.detail,
                "value": c.value if c.value is None or math.isfinite(c.value) else None,
            }
            for c in checks
        ],
    }


def report_json(checks: Sequence[Check], mission: str, urls: Mapping[int, str]) -> str:
    return json.dumps(report(checks, mission, urls), indent=2)
