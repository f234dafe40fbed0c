"""One emulated autopilot's protocol state machine.

`Vehicle.handle` takes a decoded message (and the simulated time, s) and returns the replies
for the sender; physics events and telemetry come in through `on_*` and `due`, which return
the messages they make the vehicle send. The vehicle commands its row of the shared `Fleet`;
it never moves itself. Where autopilots differ, its `Flavour` decides.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_vehicle import flavours as fl
from sim_vehicle import mission_items
from sim_vehicle import setpoints as sp
from sim_vehicle.codec import MAV, Counters, Message
from sim_vehicle.flavours import (
    ACCEPTED,
    DENIED,
    FAILED,
    MIN_SPEED,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    UNSUPPORTED_FRAME,
    Answer,
    Behaviour,
    Flavour,
)
from sim_vehicle.fleet import CTL_LAND, Fleet
from sim_vehicle.mission_items import MissionItems
from sim_vehicle.telemetry import (
    BUILDERS,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    Geo,
)
from vehicle_link.frames import geodetic_to_enu
from vehicle_link.mavlink_units import degrees_of_e7
from vehicle_link.mission.schema import Origin

# MAV_CMD
CMD_RTL, CMD_LAND, CMD_TAKEOFF = 20, 21, 22
CMD_DO_SET_MODE, CMD_DO_CHANGE_SPEED, CMD_DO_REPOSITION = 176, 178, 192
CMD_GET_HOME_POSITION = 410
CMD_ARM_DISARM = 400
CMD_GET_MESSAGE_INTERVAL, CMD_SET_MESSAGE_INTERVAL, CMD_REQUEST_MESSAGE = 510, 511, 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
FORCE_MAGIC = 21196
#: MISSION_ITEM_INT.current = 2: ArduPilot's "fly here" in GUIDED (MAVProxy's `guided`).
GUIDED_ITEM = 2
RELATIVE_ALT_FRAMES = (sp.FRAME_GLOBAL_RELATIVE_ALT, sp.FRAME_GLOBAL_RELATIVE_ALT_INT)
AMSL_FRAMES = (sp.FRAME_GLOBAL, sp.FRAME_GLOBAL_INT)
#: Take-off altitude (m above home) without a MIS_TAKEOFF_ALT parameter or a valid param7.
DEFAULT_TAKEOFF_ALT = 2.5
#: Default interval (s) of a stream switched on with "default rate" (interval 0).
DEFAULT_INTERVAL = 0.25
#: PX4 OFFBOARD needs setpoints faster than 2 Hz: every gap shorter than this (s).
OFFBOARD_MAX_GAP = 0.5
SEVERITY_CRITICAL, SEVERITY_WARNING, SEVERITY_INFO = 2, 4, 6
#: The mission protocol's messages to a vehicle (`MissionItems`).
MISSION_PROTOCOL = frozenset(
    ("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_COUNT",
     "MISSION_ITEM_INT", "MISSION_CLEAR_ALL", "MISSION_ACK")
)  # fmt: skip


@dataclass(frozen=True)
class VehicleOptions:
    """ready_delay: simulated s after boot before the position estimate is ready (arming,
    GUIDED and home are refused/absent before that). refuse_message_interval: answer
    MAV_CMD_SET/GET_MESSAGE_INTERVAL with MAV_RESULT_UNSUPPORTED, as firmware older than the
    command does (streams then follow REQUEST_DATA_STREAM and the SR0_* parameters only).
    params: parameter values at boot instead of the flavour's defaults (as a real autopilot
    keeps what was set on it; `swarm sitl` sets `sim_vehicle.sitl.mission_params`)."""

    ready_delay: float = 3.0
    refuse_message_interval: bool = False
    params: Mapping[str, float] = field(default_factory=dict)


class Vehicle:
    """Protocol state for fleet row i, system id sysid."""

    def __init__(
        self,
        i: int,
        sysid: int,
        flavour: Flavour,
        fleet: Fleet,
        geo: Geo,
        origin: Origin,
        options: VehicleOptions,
    ) -> None:
        self.i, self.sysid, self.flavour = i, sysid, flavour
        self.fleet, self.geo, self.origin, self.options = fleet, geo, origin, options
        self.counters = Counters()
        self.mode = flavour.initial_mode
        self.params = {name: p.value for name, p in flavour.params.items()}
        self.params.update(options.params)
        for key in ("SYSID_THISMAV", "MAV_SYS_ID"):
            if key in self.params:
                self.params[key] = sysid
        self.param_names = list(self.params)
        self.streams: dict[int, float] = dict(flavour.streams)
        self.next_due: dict[int, float] = dict.fromkeys(self.streams, 0.0)
        self.next_any = 0.0
        self.taking_off = False
        self.rtl_phase = 0
        self.sp_times: list[float] = []
        self.last_setpoint: sp.Setpoint | None = None
        self.setpoints_ignored = 0
        self.setpoints_rejected = 0
        #: Called with (simulated time s, decoded setpoint) for every SET_POSITION_TARGET_*
        #: addressed to this vehicle, followed or not (a recorder of what arrived).
        self.on_setpoint: Callable[[float, sp.Setpoint | sp.Rejected], None] | None = None
        self.statustext: list[str] = []
        self.mission = MissionItems(flavour.mission, self._home)
        self._apply_params()
        self._commands: dict[int, Callable[[list[float], float, Any], Answer]] = {
            CMD_ARM_DISARM: self._cmd_arm,
            CMD_TAKEOFF: self._cmd_takeoff,
            CMD_LAND: self._cmd_land,
            CMD_RTL: self._cmd_rtl,
            CMD_DO_SET_MODE: self._cmd_set_mode,
            CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            CMD_DO_REPOSITION: self._cmd_reposition,
            CMD_SET_MESSAGE_INTERVAL: self._cmd_set_interval,
            CMD_GET_MESSAGE_INTERVAL: self._cmd_get_interval,
            CMD_REQUEST_MESSAGE: self._cmd_request_message,
            CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            CMD_GET_HOME_POSITION: self._cmd_home,
        }
        if options.refuse_message_interval:
            del self._commands[CMD_SET_MESSAGE_INTERVAL], self._commands[CMD_GET_MESSAGE_INTERVAL]

    # -- state -------------------------------------------------------------------------------

    @property
    def armed(self) -> bool:
        return bool(self.fleet.armed[self.i])

    @property
    def behaviour(self) -> Behaviour:
        return self.flavour.behaviour(self.mode)

    @property
    def mode_name(self) -> str:
        return self.flavour.mode_name(self.mode)

    @property
    def takeoff_altitude(self) -> float:
        """MIS_TAKEOFF_ALT (m above home), DEFAULT_TAKEOFF_ALT without the parameter."""
        return self.params.get("MIS_TAKEOFF_ALT", DEFAULT_TAKEOFF_ALT)

    def ready(self, t: float) -> bool:
        return t >= self.options.ready_delay

    def _home(self) -> tuple[float, float, float]:
        """Home: lat, lon (deg), alt (m AMSL)."""
        g, i = self.geo, self.i
        return float(g.home_lat[i]), float(g.home_lon[i]), float(g.home_alt[i])

    def landed_state(self) -> int:
        if self.taking_off:
            return LANDED_TAKEOFF
        if not self.armed or self.fleet.on_ground(self.i):
            return LANDED_ON_GROUND
        if self.fleet.ctl[self.i] == CTL_LAND:
            return LANDED_LANDING
        return LANDED_IN_AIR

    def landed(self) -> bool:
        """Whether the land detector says on the ground (LANDED_ON_GROUND)."""
        return self.landed_state() == LANDED_ON_GROUND

    def say(self, text: str, severity: int = SEVERITY_WARNING) -> Message:
        """The STATUSTEXT announcing text (kept in `statustext` too)."""
        self.statustext.append(text)
        return MAV.statustext_encode(severity, text.encode()[:50])

    # -- parameters --------------------------------------------------------------------------

    def _apply_params(self) -> None:
        f, i, p = self.fleet, self.i, self.params
        flavour = self.flavour
        limits = (f.speed_h, f.speed_up, f.speed_dn, f.land_speed)
        for limit, name in zip(limits, flavour.speed_params, strict=True):
            limit[i] = max(p[name] * flavour.speed_scale, MIN_SPEED)  # a limit <= 0 reverses
        f.capacity_mah[i] = max(p[flavour.capacity_param], 1.0)
        f.accel_v[i] = f.model.max_accel_v

    def _param_value(self, name: str) -> Message:
        kind = self.flavour.params[name].kind
        value = self.params[name]
        if kind == fl.MAV_PARAM_TYPE_INT32 and self.flavour.int_params_bytewise:
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        else:
            wire = float(value)
        return MAV.param_value_encode(
            name.encode(), wire, kind, len(self.param_names), self.param_names.index(name)
        )

    def _param_set(self, msg: Any) -> list[Message]:
        name = str(msg.param_id)
        if name not in self.params:
            return []
        kind = self.flavour.params[name].kind
        raw = float(msg.param_value)
        if kind == fl.MAV_PARAM_TYPE_INT32:
            if self.flavour.int_params_bytewise:
                value = float(struct.unpack("<i", struct.pack("<f", raw))[0])
            else:
                value = float(round(raw)) if math.isfinite(raw) else math.nan
        else:
            value = raw
        if math.isfinite(value):
            self.params[name] = value
            self._apply_params()
            if name in fl.SR_PARAMS:
                self._data_stream(fl.SR_PARAMS[name], value, int(value > 0))
        return [self._param_value(name)]

    # -- message dispatch --------------------------------------------------------------------

    def _for_me(self, target_system: int, target_component: int = 0) -> bool:
        if target_system in (0, self.sysid) and target_component in (0, 1):
            return True
        self.counters.foreign += 1
        return False

    def handle(self, msg: Any, t: float) -> list[Message]:
        """Replies to one decoded message received at simulated time t (s)."""
        kind = msg.get_type()
        out: list[Message] = []
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_me(msg.target_system, msg.target_component):
                out.extend(self._command(msg, t))
        elif kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            if self._for_me(msg.target_system):
                self._setpoint(msg, t)
        elif kind == "SET_MODE":
            if self._for_me(msg.target_system):
                result, said = self.change_mode(int(msg.custom_mode), t)
                out.extend((*said, self._ack(11, result, msg)))
        elif kind == "REQUEST_DATA_STREAM":
            if self._for_me(msg.target_system, msg.target_component):
                self._data_stream(int(msg.req_stream_id), msg.req_message_rate, msg.start_stop)
        elif kind == "PARAM_REQUEST_LIST":
            if self._for_me(msg.target_system, msg.target_component):
                out.extend(self._param_value(n) for n in self.param_names)
        elif kind == "PARAM_REQUEST_READ":
            if self._for_me(msg.target_system, msg.target_component):
                name = str(msg.param_id)
                if 0 <= msg.param_index < len(self.param_names):
                    name = self.param_names[msg.param_index]
                if name in self.params:
                    out.append(self._param_value(name))
        elif kind == "PARAM_SET":
            if self._for_me(msg.target_system, msg.target_component):
                out.extend(self._param_set(msg))
        elif kind in MISSION_PROTOCOL:
            if not self._for_me(msg.target_system, msg.target_component):
                pass
            elif (
                kind == "MISSION_ITEM_INT"
                and msg.current == GUIDED_ITEM
                and self.flavour.flies_guided_items
            ):
                out.append(self._guided_item(msg, t))
            else:
                out.extend(self.mission.handle(msg))
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                out.append(MAV.timesync_encode(int(t * 1e9), msg.ts1))
        elif kind == "FILE_TRANSFER_PROTOCOL" and self._for_me(
            msg.target_system, msg.target_component
        ):
            out.append(self._ftp_nak(msg))
        return out

    def _ack(self, command: int, result: int, msg: Any) -> Message:
        return MAV.command_ack_encode(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _ftp_nak(self, msg: Any) -> Message:
        """MAVFTP is not offered: NAK every request (FileNotFound), clients fall back."""
        req = bytes(msg.payload)
        seq = (int.from_bytes(req[0:2], "little") + 1) & 0xFFFF
        payload = bytearray(251)
        payload[0:2] = seq.to_bytes(2, "little")
        payload[2] = req[2] if len(req) > 2 else 0
        payload[3], payload[4] = 129, 1  # NAK, size 1
        payload[5] = req[3] if len(req) > 3 else 0
        payload[12] = 10  # FileNotFound
        return MAV.file_transfer_protocol_encode(
            0, msg.get_srcSystem(), msg.get_srcComponent(), list(payload)
        )

    # -- commands ----------------------------------------------------------------------------

    def _command(self, msg: Any, t: float) -> list[Message]:
        """What the command makes the vehicle say, then its COMMAND_ACK."""
        if msg.get_type() == "COMMAND_INT":
            params = [msg.param1, msg.param2, msg.param3, msg.param4]
            params += [degrees_of_e7(msg.x), degrees_of_e7(msg.y), msg.z]
        else:
            params = [getattr(msg, f"param{k}") for k in range(1, 8)]
        handler = self._commands.get(int(msg.command))
        said: list[Message] = []
        if handler is None:
            self.counters.unsupported += 1
            result = UNSUPPORTED
        else:
            try:
                result, said = handler([float(x) for x in params], t, msg)
            except (ValueError, OverflowError):  # a NaN/inf/out-of-range parameter
                result = DENIED
        return [*said, self._ack(int(msg.command), result, msg)]

    def _cmd_arm(self, p: list[float], t: float, msg: Any) -> Answer:
        force = p[1] == FORCE_MAGIC
        f, i, refusal = self.fleet, self.i, self.flavour.refusal
        if p[0] == 1.0:
            if self.armed:
                return ACCEPTED, []
            if not self.ready(t) and not force:
                return refusal, [self.say(self.flavour.not_ready_text)]
            if self.behaviour in (Behaviour.LAND, Behaviour.RTL) and not force:
                return refusal, [self.say("Arm: Mode not armable")]
            f.armed[i] = True
            self._enter(self.behaviour, t)
            return ACCEPTED, [self.say(self.flavour.armed_text, SEVERITY_INFO)]
        if p[0] == 0.0:
            if not self.armed:
                return ACCEPTED, []
            if not self.landed() and not force:
                return refusal, [self.say("Disarm: not landed")]
            self._disarm()
            return ACCEPTED, []
        return DENIED, []

    def _disarm(self) -> None:
        self.fleet.armed[self.i] = False
        self.fleet.landed_at[self.i] = np.inf
        self.fleet.hold(self.i)
        self.taking_off = False
        self.rtl_phase = 0

    def _cmd_takeoff(self, p: list[float], t: float, msg: Any) -> Answer:
        alt = p[6]
        if msg.get_type() == "COMMAND_INT" and msg.frame in AMSL_FRAMES:
            alt -= self.origin.alt + float(self.fleet.home[self.i, 2])
        if not math.isfinite(alt) or alt <= 0.0:
            alt = self.takeoff_altitude
        if not self.armed:
            return self.flavour.refusal, [self.say("Takeoff: vehicle not armed")]
        if result := self.flavour.accept_takeoff(self, alt):
            return result, []
        self._takeoff(alt)
        return ACCEPTED, []

    def _takeoff(self, alt: float) -> None:
        f, i = self.fleet, self.i
        target = f.p[i].copy()
        target[2] = f.home[i, 2] + alt
        f.set_position(i, target)
        f.watch[i] = True
        f.deadline[i] = np.inf
        f.spool_up(i)
        f.speed_up[i], accel = self.flavour.takeoff_climb(self.params, float(f.speed_up[i]))
        f.accel_v[i] = min(max(accel, MIN_SPEED), f.accel_v[i])
        self.taking_off = True

    def _cmd_land(self, p: list[float], t: float, msg: Any) -> Answer:
        return self.change_mode(self.flavour.mode_number(self.flavour.land_mode), t)

    def _cmd_rtl(self, p: list[float], t: float, msg: Any) -> Answer:
        return self.change_mode(self.flavour.mode_number(self.flavour.rtl_mode), t)

    def _cmd_set_mode(self, p: list[float], t: float, msg: Any) -> Answer:
        if not int(p[0]) & fl.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DENIED, []
        return self.change_mode(self.flavour.custom_mode(p), t)

    def _cmd_change_speed(self, p: list[float], t: float, msg: Any) -> Answer:
        if p[1] > 0.0 and math.isfinite(p[1]):
            self.fleet.speed_h[self.i] = min(p[1], self.fleet.model.max_speed_h)
        return ACCEPTED, []

    def _location(self, lat: float, lon: float, alt: float, relative: bool) -> np.ndarray:
        """A commanded location (deg, deg, m AMSL or above home) in the mission frame."""
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and math.isfinite(alt)):
            raise ValueError("no such location")
        if relative:
            alt += self.origin.alt + float(self.fleet.home[self.i, 2])
        return np.asarray(geodetic_to_enu(lat, lon, alt, self.origin), dtype=float).reshape(3)

    def _fly_to(self, target: np.ndarray) -> None:
        f, i = self.fleet, self.i
        if self.armed and not f.on_ground(i):
            self.taking_off = False
            f.set_position(i, target)
            f.deadline[i] = np.inf

    def _cmd_reposition(self, p: list[float], t: float, msg: Any) -> Answer:
        """MAV_CMD_DO_REPOSITION (MAVSDK's goto_location): fly to lat, lon (p[4], p[5] deg)
        at p[6] m (AMSL; above home in a relative frame), in the mode the flavour's
        `reposition_mode` switches to (param2: MAV_DO_REPOSITION_FLAGS)."""
        command_int = msg.get_type() == "COMMAND_INT"
        if command_int and self.flavour.reposition_amsl_only and msg.frame not in AMSL_FRAMES:
            return UNSUPPORTED_FRAME, []
        target = self._location(p[4], p[5], p[6], command_int and msg.frame in RELATIVE_ALT_FRAMES)
        result, said = self.flavour.reposition_mode(self, p[1], t)
        if result:
            return result, said
        if self.behaviour in (Behaviour.GUIDED, Behaviour.HOLD):
            self._fly_to(target)
        return ACCEPTED, said

    def _guided_item(self, msg: Any, t: float) -> Message:
        """ArduCopter's MISSION_ITEM_INT with current = 2: fly there, in GUIDED only."""
        result = mission_items.ERROR
        if self.behaviour == Behaviour.GUIDED:
            try:
                target = self._location(
                    degrees_of_e7(msg.x),
                    degrees_of_e7(msg.y),
                    float(msg.z),
                    msg.frame in RELATIVE_ALT_FRAMES,
                )
            except ValueError:
                target = None
            if target is not None:
                self._fly_to(target)
                result = mission_items.ACCEPTED
        return MAV.mission_ack_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), result, msg.mission_type
        )

    def _cmd_set_interval(self, p: list[float], t: float, msg: Any) -> Answer:
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return DENIED, []
        msg_id, interval_us = int(p[0]), p[1]
        if msg_id not in BUILDERS:
            return FAILED, []
        if interval_us < 0:
            self.streams.pop(msg_id, None)
        else:
            default = self.flavour.streams.get(msg_id, DEFAULT_INTERVAL)
            self.streams[msg_id] = default if interval_us == 0 else interval_us * 1e-6
            self.next_due[msg_id] = t
            self.next_any = min(self.next_any, t)
        return ACCEPTED, []

    def _cmd_get_interval(self, p: list[float], t: float, msg: Any) -> Answer:
        if not 0 <= p[0] <= 65535:
            return DENIED, []
        msg_id = int(p[0])
        interval = self.streams.get(msg_id)
        us = -1 if interval is None else int(interval * 1e6)
        return ACCEPTED, [MAV.message_interval_encode(msg_id, us)]

    def _cmd_request_message(self, p: list[float], t: float, msg: Any) -> Answer:
        builder = BUILDERS.get(int(p[0])) if math.isfinite(p[0]) else None
        reply = None if builder is None else builder(self, t)
        if reply is None:
            return FAILED, []
        return ACCEPTED, [reply]

    def _cmd_capabilities(self, p: list[float], t: float, msg: Any) -> Answer:
        return ACCEPTED, [BUILDERS[fl.AUTOPILOT_VERSION](self, t)]

    def _cmd_home(self, p: list[float], t: float, msg: Any) -> Answer:
        return self._cmd_request_message([float(fl.HOME_POSITION)], t, msg)

    def _data_stream(self, stream: int, rate_hz: float, start: int) -> None:
        for msg_id in fl.DATA_STREAMS.get(stream, ()):
            if start and 0 < rate_hz < math.inf:
                self.streams[msg_id] = 1.0 / rate_hz
                self.next_due[msg_id] = self.fleet.t
                self.next_any = min(self.next_any, self.fleet.t)
            else:
                self.streams.pop(msg_id, None)

    # -- modes -------------------------------------------------------------------------------

    def change_mode(self, custom: int, t: float) -> Answer:
        """A client's switch to custom_mode at t (s), refused as the flavour refuses."""
        if custom not in self.flavour.modes:
            return self.flavour.unknown_mode, []
        behaviour = self.flavour.behaviour(custom)
        if behaviour in (Behaviour.GUIDED, Behaviour.RTL) and not self.ready(t):
            return self.flavour.refusal, [self.say("Mode change failed: requires position")]
        if behaviour == Behaviour.OFFBOARD and not self._streaming(t):
            return TEMPORARILY_REJECTED, [self.say("Offboard: no setpoint stream")]
        if behaviour == Behaviour.TAKEOFF and not self.armed:
            self.mode = custom
            return ACCEPTED, []
        self.mode = custom
        self._enter(behaviour, t)
        return ACCEPTED, []

    def switch_mode(self, name: str, t: float) -> None:
        """The autopilot's own switch to mode `name` of the flavour at t (s): no checks."""
        self.mode = self.flavour.mode_number(name)
        self._enter(self.behaviour, t)

    def _enter(self, behaviour: Behaviour, t: float) -> None:
        """Start flying the behaviour of the mode just entered."""
        f, i = self.fleet, self.i
        self.taking_off = False
        self._apply_params()  # a take-off's climb speed no longer applies
        self.rtl_phase = 0
        f.deadline[i] = np.inf
        airborne = not f.on_ground(i)
        if behaviour == Behaviour.OFFBOARD and self.last_setpoint is not None:
            self.apply_setpoint(self.last_setpoint)
            f.deadline[i] = self.sp_times[-1] + self.params["COM_OF_LOSS_T"]
        elif behaviour == Behaviour.TAKEOFF:
            self._takeoff(self.takeoff_altitude)
        elif behaviour == Behaviour.LAND and airborne:
            f.land(i)
        elif behaviour == Behaviour.RTL and airborne:
            target = f.p[i].copy()
            target[2] = max(target[2], f.home[i, 2] + self.flavour.rtl_altitude(self.params))
            f.set_position(i, target)
            f.watch[i] = True
            self.rtl_phase = 1
        else:
            f.hold(i)

    def _streaming(self, t: float) -> bool:
        times = self.sp_times
        return (
            len(times) >= 2
            and t - times[-1] < OFFBOARD_MAX_GAP
            and times[-1] - times[-2] < OFFBOARD_MAX_GAP
        )

    # -- setpoints ---------------------------------------------------------------------------

    def _setpoint(self, msg: Any, t: float) -> None:
        f, i = self.fleet, self.i
        decoded = sp.decode(msg, f.home[i], f.p[i], float(f.heading[i]), self.origin)
        if self.on_setpoint is not None:
            self.on_setpoint(t, decoded)
        self.flavour.setpoint(self, decoded, t)

    def apply_setpoint(self, s: sp.Setpoint) -> None:
        """Fly the setpoint (position, else velocity, else acceleration; yaw if given)."""
        f, i = self.fleet, self.i
        if s.yaw is not None:
            f.heading[i] = s.yaw
        if s.position is not None:
            f.set_position(i, s.position, s.velocity, s.acceleration)
        elif s.velocity is not None:
            f.set_velocity(i, s.velocity, s.acceleration)
        elif s.acceleration is not None:
            f.set_acceleration(i, s.acceleration)

    # -- physics events ----------------------------------------------------------------------

    def on_arrived(self, t: float) -> list[Message]:
        """At the target of a take-off or of a return's leg: its next step (says nothing)."""
        f, i = self.fleet, self.i
        if self.taking_off:
            self.taking_off = False
            self._apply_params()  # the climb speed back from the take-off's
            if self.flavour.takeoff_done_mode is not None:
                self.mode = self.flavour.takeoff_done_mode
        elif self.rtl_phase == 1:
            target = f.home[i].copy()
            target[2] = f.p[i, 2]
            f.set_position(i, target)
            f.watch[i] = True
            self.rtl_phase = 2
        elif self.rtl_phase == 2:
            self.rtl_phase = 0
            f.land(i)
        return []

    def auto_disarm_delay(self) -> float:
        """Seconds armed on the ground without a take-off before the autopilot disarms
        (the flavour's `disarm_delay_param`); <= 0: never."""
        return float(self.params[self.flavour.disarm_delay_param])

    def auto_disarm(self, t: float) -> list[Message]:
        self._disarm()
        return [self.say("Disarming: no take-off", SEVERITY_INFO)]

    def on_touchdown(self, t: float) -> list[Message]:
        """On the ground while landing (each step): disarmed once the model's
        `land_detect` s have passed since the touch-down."""
        f, i = self.fleet, self.i
        f.landed_at[i] = min(f.landed_at[i], t)
        if t - f.landed_at[i] < f.model.land_detect:
            return []
        self._disarm()
        return [self.say("Landed, disarmed", SEVERITY_INFO)]

    def failsafe(self, mode: str, text: str, t: float) -> list[Message]:
        """The autopilot's own failsafe (battery, EKF, radio): switch to `mode` (a mode name
        of the flavour), fly it, and announce `text` in a STATUSTEXT (severity critical)."""
        self.switch_mode(mode, t)
        return [self.say(text, SEVERITY_CRITICAL)]

    def on_deadline(self, t: float) -> list[Message]:
        """The setpoint watchdog fired (the flavour's `setpoint_timeout`)."""
        return self.flavour.setpoint_timeout(self, t)

    # -- telemetry ---------------------------------------------------------------------------

    def due(self, t: float) -> list[Message]:
        """Stream messages due at simulated time t (s)."""
        if t < self.next_any:
            return []
        out: list[Message] = []
        nxt = math.inf
        for msg_id, interval in self.streams.items():
            due = self.next_due.get(msg_id, t)
            if t >= due:
                m = BUILDERS[msg_id](self, t)
                if m is not None:
                    out.append(m)
                due = due + interval if due + interval > t else t + interval
                self.next_due[msg_id] = due
            nxt = min(nxt, due)
        self.next_any = nxt
        return out
