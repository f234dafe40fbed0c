"""Autopilot flavours: mode tables, heartbeat identity, parameter defaults, default streams.

A flavour is what makes an emulated vehicle look like ArduCopter or like PX4 to a client.
Modes are kept as the flavour's raw `custom_mode` number; `Behaviour` says what the vehicle
does in it. Parameter values are SI unless the real autopilot uses other units (ArduPilot
WPNAV_* in cm/s, as on the real thing).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from sim_vehicle.mission_items import ARDUPILOT as ARDUPILOT_LISTS
from sim_vehicle.mission_items import PX4 as PX4_LISTS
from sim_vehicle.mission_items import Conventions
from vehicle_link.control import AUTOPILOT_POSITION_GAIN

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


@dataclass(frozen=True)
class Param:
    """A parameter's default value and MAVLink type (MAV_PARAM_TYPE_*)."""

    value: float
    kind: int = MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class Flavour:
    """One autopilot's identity and conventions.

    modes: custom_mode -> (name, behaviour); initial_mode: custom_mode at boot;
    streams: default message intervals at boot (message id -> s);
    int_params_bytewise: PX4 sends integer params bit-cast into the float field;
    mission: how it keeps its mission, fence and rally lists."""

    name: str
    autopilot: int
    modes: dict[int, tuple[str, Behaviour]]
    initial_mode: int
    params: dict[str, Param]
    streams: dict[int, float] = field(default_factory=dict)
    int_params_bytewise: bool = False
    mission: Conventions = PX4_LISTS
    flight_sw_version: int = 0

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

ARDUCOPTER_MODES: dict[int, tuple[str, Behaviour]] = {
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

# PX4 main modes and AUTO sub modes (px4_custom_mode.h).
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION = 1, 2, 3, 4
PX4_AUTO_RTL, PX4_AUTO_LAND = 5, 6

PX4_MODES: dict[int, tuple[str, Behaviour]] = {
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

ARDUPILOT = Flavour(
    name="ardupilot",
    autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes=ARDUCOPTER_MODES,
    initial_mode=0,
    params={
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
    },
    streams={HEARTBEAT: 1.0},
    mission=ARDUPILOT_LISTS,
    flight_sw_version=(4 << 24) | (6 << 16) | (0 << 8) | 255,
)

PX4 = Flavour(
    name="px4",
    autopilot=MAV_AUTOPILOT_PX4,
    modes=PX4_MODES,
    initial_mode=px4_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER),
    params={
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
    },
    streams={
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
    },
    int_params_bytewise=True,
    flight_sw_version=(1 << 24) | (15 << 16) | (0 << 8) | 255,
)

FLAVOURS = {f.name: f for f in (ARDUPILOT, PX4)}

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
