"""Autopilot flavours: one class per autopilot, holding its mode table, heartbeat identity,
parameter defaults and default streams, and how it answers where autopilots differ.

A flavour is what makes an emulated vehicle look like ArduCopter or like PX4 to a client.
Modes are kept as the flavour's raw `custom_mode` number; `Behaviour` says what the vehicle
does in it. Parameter values are SI unless the real autopilot uses other units (ArduPilot
WPNAV_* in cm/s, as on the real thing). The behaviour methods act on a `Vehicle` and its
fleet row; the vehicle keeps everything the autopilots share.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from sim_vehicle import setpoints as sp
from sim_vehicle.codec import Message
from sim_vehicle.fleet import CTL_POS
from sim_vehicle.mission_items import ARDUPILOT as ARDUPILOT_LISTS
from sim_vehicle.mission_items import PX4 as PX4_LISTS
from sim_vehicle.mission_items import Conventions
from vehicle_link.control import AUTOPILOT_POSITION_GAIN

if TYPE_CHECKING:
    from sim_vehicle.vehicle import Vehicle

# MAVLink enums used here (common.xml).
MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
UNSUPPORTED_FRAME = 9  # MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME
#: Speed parameters are floored at this (m/s).
MIN_SPEED = 0.1
#: DO_REPOSITION's param2 bit: switch to the mode that flies it (MAV_DO_REPOSITION_FLAGS).
REPOSITION_CHANGE_MODE = 1

#: A command's MAV_RESULT and the messages it sends before its COMMAND_ACK.
Answer = tuple[int, list[Message]]


class Behaviour(Enum):
    """What a vehicle does in a mode."""

    HOLD = "hold"  # keep the current position (LOITER, BRAKE, HOLD, manual modes w/o RC)
    GUIDED = "guided"  # ArduPilot GUIDED: obey setpoints
    OFFBOARD = "offboard"  # PX4 OFFBOARD: obey setpoints, needs the stream
    TAKEOFF = "takeoff"  # PX4 AUTO.TAKEOFF
    LAND = "land"
    RTL = "rtl"


def px4_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode from main and sub mode: (main << 16) | (sub << 24)."""
    return (main << 16) | (sub << 24)


def wants_mode_change(flags: float) -> bool:
    """Whether DO_REPOSITION's param2 (MAV_DO_REPOSITION_FLAGS) asks for the mode switch."""
    return math.isfinite(flags) and bool(int(flags) & REPOSITION_CHANGE_MODE)


@dataclass(frozen=True)
class Param:
    """A parameter's default value and MAVLink type (MAV_PARAM_TYPE_*)."""

    value: float
    kind: int = MAV_PARAM_TYPE_REAL32


# Message ids (common.xml).
HEARTBEAT = 0
SYS_STATUS = 1
GPS_RAW_INT = 24
ATTITUDE = 30
LOCAL_POSITION_NED = 32
GLOBAL_POSITION_INT = 33
GPS_GLOBAL_ORIGIN = 49
VFR_HUD = 74
POSITION_TARGET_LOCAL_NED = 85
BATTERY_STATUS = 147
AUTOPILOT_VERSION = 148
EXTENDED_SYS_STATE = 245
HOME_POSITION = 242
CAMERA_TRACKING_GEO_STATUS = 276

# PX4 main modes and AUTO sub modes (px4_custom_mode.h).
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION = 1, 2, 3, 4
PX4_AUTO_RTL, PX4_AUTO_LAND = 5, 6

_INT = MAV_PARAM_TYPE_INT32

#: ArduPilot's SR0_* stream-rate parameters -> MAV_DATA_STREAM group.
SR_PARAMS = {
    "SR0_RAW_SENS": 1,
    "SR0_EXT_STAT": 2,
    "SR0_RC_CHAN": 3,
    "SR0_POSITION": 6,
    "SR0_EXTRA1": 10,
    "SR0_EXTRA2": 11,
    "SR0_EXTRA3": 12,
}

# ArduPilot REQUEST_DATA_STREAM groups (MAV_DATA_STREAM_*) -> message ids.
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    1: (),  # RAW_SENSORS
    2: (SYS_STATUS, GPS_RAW_INT, POSITION_TARGET_LOCAL_NED),  # EXTENDED_STATUS
    3: (),  # RC_CHANNELS
    6: (GLOBAL_POSITION_INT, LOCAL_POSITION_NED),  # POSITION
    10: (ATTITUDE,),  # EXTRA1
    11: (VFR_HUD,),  # EXTRA2
    12: (BATTERY_STATUS, EXTENDED_SYS_STATE),  # EXTRA3
}
DATA_STREAMS[0] = tuple(m for ids in DATA_STREAMS.values() for m in ids)  # ALL


class Flavour(ABC):
    """One autopilot's identity, conventions and answers.

    modes: custom_mode -> (name, behaviour); initial_mode: custom_mode at boot;
    streams: default message intervals at boot (message id -> s);
    int_params_bytewise: PX4 sends integer params bit-cast into the float field;
    mission: how it keeps its mission, fence and rally lists."""

    name: ClassVar[str]
    autopilot: ClassVar[int]
    modes: ClassVar[dict[int, tuple[str, Behaviour]]]
    initial_mode: ClassVar[int]
    params: ClassVar[dict[str, Param]]
    streams: ClassVar[dict[int, float]] = {}
    int_params_bytewise: ClassVar[bool] = False
    mission: ClassVar[Conventions] = PX4_LISTS
    flight_sw_version: ClassVar[int] = 0

    #: MAV_RESULT of a command refused in the vehicle's present state (estimate not ready,
    #: mode not armable, not armed, not landed).
    refusal: ClassVar[int]
    #: MAV_RESULT of a switch to a custom_mode the autopilot does not have.
    unknown_mode: ClassVar[int]
    #: STATUSTEXT of an arming refused before the position estimate is ready, and the one
    #: (severity info) an arming done says, as the autopilot's own say them.
    not_ready_text: ClassVar[str]
    armed_text: ClassVar[str]
    #: Names of the modes MAV_CMD_NAV_LAND and MAV_CMD_NAV_RETURN_TO_LAUNCH switch to.
    land_mode: ClassVar[str]
    rtl_mode: ClassVar[str]
    #: The parameter (s) an armed vehicle waits on the ground without a take-off before it
    #: disarms itself (<= 0: never).
    disarm_delay_param: ClassVar[str]
    #: The parameters of the horizontal, climb, descent and final landing speeds, in
    #: units of speed_scale m/s, and of the battery capacity (mAh).
    speed_params: ClassVar[tuple[str, str, str, str]]
    speed_scale: ClassVar[float] = 1.0
    capacity_param: ClassVar[str]
    #: Whether a MISSION_ITEM_INT with current = 2 is a "fly here" (else a mission item).
    flies_guided_items: ClassVar[bool] = False
    #: Whether a COMMAND_INT DO_REPOSITION is refused in frames other than
    #: MAV_FRAME_GLOBAL(_INT) (MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME).
    reposition_amsl_only: ClassVar[bool] = False
    #: The custom_mode a finished take-off switches to (None: the mode stays).
    takeoff_done_mode: ClassVar[int | None] = None

    def mode_name(self, custom_mode: int) -> str:
        return self.modes.get(custom_mode, (f"MODE({custom_mode})", Behaviour.HOLD))[0]

    def behaviour(self, custom_mode: int) -> Behaviour:
        return self.modes.get(custom_mode, ("", Behaviour.HOLD))[1]

    def mode_number(self, name: str) -> int:
        for number, (mode_name, _) in self.modes.items():
            if mode_name == name:
                return number
        raise KeyError(name)

    def base_mode(self, armed: bool) -> int:
        """HEARTBEAT base_mode: custom mode enabled, guided + stabilise, SAFETY_ARMED if armed."""
        flags = (
            MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MAV_MODE_FLAG_GUIDED_ENABLED
            | MAV_MODE_FLAG_STABILIZE_ENABLED
        )
        return flags | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)

    # --- per autopilot --------------------------------------------------------------------
    @abstractmethod
    def custom_mode(self, p: list[float]) -> int:
        """The custom_mode MAV_CMD_DO_SET_MODE asks for (params p[0..6])."""

    @abstractmethod
    def rtl_altitude(self, params: dict[str, float]) -> float:
        """The height (m above home) a return to launch climbs to before it flies home."""

    @abstractmethod
    def takeoff_climb(self, params: dict[str, float], speed_up: float) -> tuple[float, float]:
        """A take-off's climb speed (m/s, from the present limit speed_up) and its vertical
        acceleration (m/s²)."""

    @abstractmethod
    def accept_takeoff(self, v: Vehicle, alt: float) -> int:
        """MAV_CMD_NAV_TAKEOFF to alt m above home on an armed vehicle: the MAV_RESULT, with
        the mode and parameters it sets; the climb itself is the vehicle's."""

    @abstractmethod
    def reposition_mode(self, v: Vehicle, flags: float, t: float) -> Answer:
        """DO_REPOSITION with param2 flags at t (s): switch to the mode that flies it."""

    @abstractmethod
    def setpoint(self, v: Vehicle, s: sp.Setpoint | sp.Rejected, t: float) -> None:
        """Follow, ignore or refuse a decoded SET_POSITION_TARGET_* received at t (s)."""

    @abstractmethod
    def setpoint_timeout(self, v: Vehicle, t: float) -> list[Message]:
        """The setpoint watchdog fired at t (s): what the autopilot does and says."""


class ArduPilotFlavour(Flavour):
    """ArduCopter."""

    name = "ardupilot"
    autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA
    modes: ClassVar[dict[int, tuple[str, Behaviour]]] = {
        0: ("STABILIZE", Behaviour.HOLD),
        1: ("ACRO", Behaviour.HOLD),
        2: ("ALT_HOLD", Behaviour.HOLD),
        3: ("AUTO", Behaviour.HOLD),
        4: ("GUIDED", Behaviour.GUIDED),
        5: ("LOITER", Behaviour.HOLD),
        6: ("RTL", Behaviour.RTL),
        7: ("CIRCLE", Behaviour.HOLD),
        9: ("LAND", Behaviour.LAND),
        16: ("POSHOLD", Behaviour.HOLD),
        17: ("BRAKE", Behaviour.HOLD),
        21: ("SMART_RTL", Behaviour.RTL),
    }
    initial_mode = 0
    params: ClassVar[dict[str, Param]] = {
        "SYSID_THISMAV": Param(1, _INT),
        "GUID_TIMEOUT": Param(3.0),  # s, velocity/acceleration setpoint timeout
        "WPNAV_SPEED": Param(1000.0),  # cm/s, horizontal speed of position targets
        "WPNAV_SPEED_UP": Param(250.0),  # cm/s
        "WPNAV_SPEED_DN": Param(150.0),  # cm/s
        "WPNAV_ACCEL_Z": Param(100.0),  # cm/s², vertical acceleration of a take-off
        "LAND_SPEED": Param(50.0),  # cm/s, final descent
        "RTL_ALT": Param(1500.0),  # cm above home
        "FS_GCS_ENABLE": Param(0, _INT),  # failsafe action on GCS loss (0 disabled)
        "SYSID_MYGCS": Param(255, _INT),  # the GCS it watches (newer firmware: MAV_GCS_SYSID)
        "FS_OPTIONS": Param(0, _INT),
        "DISARM_DELAY": Param(10, _INT),  # s armed on the ground before auto-disarm (0 off)
        "BATT_CAPACITY": Param(5000, _INT),  # mAh
        "ARMING_CHECK": Param(1, _INT),
        # stream rates (Hz) of the MAV_DATA_STREAM groups on this link, as REQUEST_DATA_STREAM
        **{name: Param(0, _INT) for name in SR_PARAMS},
    }
    streams: ClassVar[dict[int, float]] = {HEARTBEAT: 1.0}
    mission = ARDUPILOT_LISTS
    flight_sw_version = (4 << 24) | (6 << 16) | (0 << 8) | 255

    #: ArduCopter refuses a command, or a mode it lacks, with MAV_RESULT_FAILED; an
    #: arming before its EKF has a position fails its PreArm check.
    refusal = FAILED
    unknown_mode = FAILED
    not_ready_text = "PreArm: Need Position Estimate"
    armed_text = "Arming motors"
    land_mode, rtl_mode = "LAND", "RTL"
    #: ArduCopter disarms after DISARM_DELAY s armed on the ground (0: never).
    disarm_delay_param = "DISARM_DELAY"
    speed_params = ("WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "LAND_SPEED")
    speed_scale = 0.01  # cm/s
    capacity_param = "BATT_CAPACITY"
    #: MAVProxy's `guided`: ArduCopter flies to a MISSION_ITEM_INT with current = 2.
    flies_guided_items = True
    #: Height above home (m) below which a take-off has not left the ground yet (its land
    #: detector still says landed while the motors spool up and the climb begins).
    liftoff_height = 0.3

    def custom_mode(self, p: list[float]) -> int:
        """ArduCopter takes its mode number in param2."""
        return int(p[1])

    def rtl_altitude(self, params: dict[str, float]) -> float:
        """RTL_ALT, in cm."""
        return params["RTL_ALT"] / 100.0

    def takeoff_climb(self, params: dict[str, float], speed_up: float) -> tuple[float, float]:
        """ArduCopter climbs at its climb speed, accelerating at WPNAV_ACCEL_Z (cm/s²)."""
        return speed_up, params["WPNAV_ACCEL_Z"] * 0.01

    def accept_takeoff(self, v: Vehicle, alt: float) -> int:
        """ArduCopter takes off in GUIDED from the ground only (MAV_RESULT_FAILED else)."""
        if v.behaviour != Behaviour.GUIDED or not v.fleet.on_ground(v.i):
            return FAILED
        return ACCEPTED

    def reposition_mode(self, v: Vehicle, flags: float, t: float) -> Answer:
        """ArduCopter flies a reposition in GUIDED: it switches there with the change-mode
        flag and refuses with MAV_RESULT_DENIED without it."""
        if v.behaviour == Behaviour.GUIDED:
            return ACCEPTED, []
        if not wants_mode_change(flags):
            return DENIED, []
        return v.change_mode(self.mode_number("GUIDED"), t)

    def setpoint(self, v: Vehicle, s: sp.Setpoint | sp.Rejected, t: float) -> None:
        """ArduCopter follows setpoints in GUIDED only, and not while landed (take off
        first). One before lift-off cancels the take-off, and velocity control leaves a
        vehicle that has not lifted off on the ground (it disarms after DISARM_DELAY). One
        it cannot follow makes it brake to a hold. A velocity or acceleration setpoint
        times out after GUID_TIMEOUT s; a position target holds."""
        f, i = v.fleet, v.i
        if v.taking_off and f.height(i) < self.liftoff_height:
            v.taking_off = False
            f.hold(i)
        if v.behaviour != Behaviour.GUIDED or v.landed():
            v.setpoints_ignored += 1
            return
        if isinstance(s, sp.Rejected):
            v.setpoints_rejected += 1
            v.taking_off = False
            f.brake(i)
            return
        v.sp_times = [*v.sp_times[-1:], t]
        v.taking_off = False
        v.apply_setpoint(s)
        if s.velocity is not None or s.acceleration is not None:
            f.deadline[i] = t + v.params["GUID_TIMEOUT"]
        else:
            f.deadline[i] = np.inf

    def setpoint_timeout(self, v: Vehicle, t: float) -> list[Message]:
        """GUID_TIMEOUT in GUIDED: ArduCopter keeps a position target fed forward, and
        brakes to a hold from a velocity or acceleration setpoint; silently."""
        f, i = v.fleet, v.i
        if v.behaviour == Behaviour.GUIDED:
            if f.ctl[i] == CTL_POS:  # position + feed-forward: keep the position target
                f.set_position(i, f.target[i].copy())
            else:
                f.brake(i)
        return []


class PX4Flavour(Flavour):
    """PX4 (multicopter)."""

    name = "px4"
    autopilot = MAV_AUTOPILOT_PX4
    modes: ClassVar[dict[int, tuple[str, Behaviour]]] = {
        px4_mode(PX4_MAIN_MANUAL): ("MANUAL", Behaviour.HOLD),
        px4_mode(PX4_MAIN_ALTCTL): ("ALTCTL", Behaviour.HOLD),
        px4_mode(PX4_MAIN_POSCTL): ("POSCTL", Behaviour.HOLD),
        px4_mode(PX4_MAIN_ACRO): ("ACRO", Behaviour.HOLD),
        px4_mode(PX4_MAIN_STABILIZED): ("STABILIZED", Behaviour.HOLD),
        px4_mode(PX4_MAIN_OFFBOARD): ("OFFBOARD", Behaviour.OFFBOARD),
        px4_mode(PX4_MAIN_AUTO, PX4_AUTO_READY): ("AUTO.READY", Behaviour.HOLD),
        px4_mode(PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF): ("AUTO.TAKEOFF", Behaviour.TAKEOFF),
        px4_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER): ("AUTO.LOITER", Behaviour.HOLD),
        px4_mode(PX4_MAIN_AUTO, PX4_AUTO_MISSION): ("AUTO.MISSION", Behaviour.HOLD),
        px4_mode(PX4_MAIN_AUTO, PX4_AUTO_RTL): ("AUTO.RTL", Behaviour.RTL),
        px4_mode(PX4_MAIN_AUTO, PX4_AUTO_LAND): ("AUTO.LAND", Behaviour.LAND),
    }
    initial_mode = px4_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER)
    params: ClassVar[dict[str, Param]] = {
        "MAV_SYS_ID": Param(1, _INT),
        "COM_OF_LOSS_T": Param(1.0),  # s, offboard setpoint loss timeout
        # offboard-loss action: 0..2 position/altitude/manual (hold), 3 RTL, 4 land, 5 hold
        "COM_OBL_RC_ACT": Param(0, _INT),
        "MIS_TAKEOFF_ALT": Param(2.5),  # m above home
        "COM_DISARM_PRFLT": Param(10.0),  # s armed on the ground before auto-disarm (<= 0 off)
        "MPC_XY_VEL_MAX": Param(12.0),  # m/s
        "MPC_ACC_HOR": Param(3.0),  # m/s², horizontal acceleration of its own modes
        "MPC_JERK_AUTO": Param(4.0),  # m/s³, and its jerk
        "MPC_XY_P": Param(AUTOPILOT_POSITION_GAIN),  # 1/s, the emulator's position loop
        "MPC_Z_VEL_MAX_UP": Param(3.0),  # m/s
        "MPC_TKO_SPEED": Param(1.5),  # m/s, take-off climb
        "MPC_TKO_RAMP_T": Param(3.0),  # s, the take-off's climb speed ramps up over it
        "MPC_Z_VEL_MAX_DN": Param(1.5),  # m/s
        "MPC_LAND_SPEED": Param(0.7),  # m/s
        "RTL_RETURN_ALT": Param(30.0),  # m above home
        "BAT1_CAPACITY": Param(5000.0),  # mAh
    }
    streams: ClassVar[dict[int, float]] = {
        HEARTBEAT: 1.0,
        SYS_STATUS: 1.0,
        BATTERY_STATUS: 1.0,
        GPS_RAW_INT: 1.0,
        EXTENDED_SYS_STATE: 1.0,
        HOME_POSITION: 2.0,
        GLOBAL_POSITION_INT: 0.1,
        LOCAL_POSITION_NED: 0.1,
        ATTITUDE: 0.1,
        VFR_HUD: 0.25,
        POSITION_TARGET_LOCAL_NED: 0.1,
    }
    int_params_bytewise = True
    flight_sw_version = (1 << 24) | (15 << 16) | (0 << 8) | 255

    #: PX4 refuses a command with MAV_RESULT_TEMPORARILY_REJECTED ("Arming denied" for an
    #: arming before its estimate is ready) and a mode it lacks with MAV_RESULT_DENIED.
    refusal = TEMPORARILY_REJECTED
    unknown_mode = DENIED
    not_ready_text = "Arming denied"
    armed_text = "Armed by external command"
    land_mode, rtl_mode = "AUTO.LAND", "AUTO.RTL"
    #: PX4 disarms after COM_DISARM_PRFLT s armed on the ground without a take-off (<= 0:
    #: never).
    disarm_delay_param = "COM_DISARM_PRFLT"
    speed_params = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_LAND_SPEED")
    capacity_param = "BAT1_CAPACITY"
    #: PX4 takes a COMMAND_INT reposition in MAV_FRAME_GLOBAL(_INT) only.
    reposition_amsl_only = True
    #: PX4 holds in AUTO.LOITER once AUTO.TAKEOFF has reached its altitude.
    takeoff_done_mode = px4_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER)

    def custom_mode(self, p: list[float]) -> int:
        """PX4 takes its main mode in param2 and AUTO's sub mode in param3 (AUTO alone:
        AUTO.LOITER)."""
        main, sub = int(p[1]), int(p[2])
        if main == PX4_MAIN_AUTO and sub == 0:
            sub = PX4_AUTO_LOITER
        return px4_mode(main, sub if main == PX4_MAIN_AUTO else 0)

    def rtl_altitude(self, params: dict[str, float]) -> float:
        """RTL_RETURN_ALT, in m."""
        return params["RTL_RETURN_ALT"]

    def takeoff_climb(self, params: dict[str, float], speed_up: float) -> tuple[float, float]:
        """PX4 climbs at MPC_TKO_SPEED at most, ramping up to it over MPC_TKO_RAMP_T s."""
        climb = min(params["MPC_TKO_SPEED"], speed_up)
        return climb, climb / max(params["MPC_TKO_RAMP_T"], 1e-3)

    def accept_takeoff(self, v: Vehicle, alt: float) -> int:
        """PX4 keeps the altitude as MIS_TAKEOFF_ALT and switches to AUTO.TAKEOFF."""
        v.params["MIS_TAKEOFF_ALT"] = alt
        v.mode = px4_mode(PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF)
        return ACCEPTED

    def reposition_mode(self, v: Vehicle, flags: float, t: float) -> Answer:
        """PX4 1.17 takes a reposition with the mode switch flag only (MAV_RESULT_UNSUPPORTED
        otherwise), switches to AUTO.LOITER and holds at the new location there."""
        if not wants_mode_change(flags) or int(flags) & ~REPOSITION_CHANGE_MODE:
            return UNSUPPORTED, []
        return v.change_mode(px4_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER), t)

    def setpoint(self, v: Vehicle, s: sp.Setpoint | sp.Rejected, t: float) -> None:
        """PX4 keeps the latest setpoint in any mode (OFFBOARD starts from it) and follows
        it in OFFBOARD, where it times out after COM_OF_LOSS_T s; it drops one it cannot
        follow and keeps flying the last."""
        if isinstance(s, sp.Rejected):
            v.setpoints_rejected += 1
            return
        v.sp_times = [*v.sp_times[-1:], t]
        v.last_setpoint = s
        if v.behaviour == Behaviour.OFFBOARD:
            v.apply_setpoint(s)
            v.fleet.deadline[v.i] = t + v.params["COM_OF_LOSS_T"]

    def setpoint_timeout(self, v: Vehicle, t: float) -> list[Message]:
        """COM_OF_LOSS_T in OFFBOARD: PX4 says so and switches as COM_OBL_RC_ACT says
        (3 AUTO.RTL, 4 AUTO.LAND, else AUTO.LOITER, which it brakes into at MPC_ACC_HOR
        and MPC_JERK_AUTO before it holds)."""
        if v.behaviour != Behaviour.OFFBOARD:
            return []
        action = int(v.params["COM_OBL_RC_ACT"])
        name = {3: "AUTO.RTL", 4: "AUTO.LAND"}.get(action, "AUTO.LOITER")
        said = [v.say(f"Failsafe: offboard lost, {name}")]
        v.switch_mode(name, t)
        if name == "AUTO.LOITER":
            v.fleet.hold_stopping(
                v.i, v.params["MPC_ACC_HOR"], max(v.params["MPC_JERK_AUTO"], MIN_SPEED)
            )
        return said


ARDUPILOT = ArduPilotFlavour()
PX4 = PX4Flavour()
FLAVOURS: dict[str, Flavour] = {f.name: f for f in (ARDUPILOT, PX4)}
