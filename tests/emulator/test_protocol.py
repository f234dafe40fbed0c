"""The protocol core without sockets: commands, modes, setpoints, params, streams."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from sim_vehicle import flavours as fl
from tests.emulator.harness import ACC_MASK, POS_MASK, VEL_ACC_MASK, VEL_MASK, Bench

ACCEPTED, TEMP_REJECTED, UNSUPPORTED, FAILED = 0, 1, 3, 4


def test_unknown_command_is_unsupported_and_acked_to_sender() -> None:
    b = Bench()
    assert b.command(0, 31999) == UNSUPPORTED
    assert b.em.vehicles[0].counters.unsupported == 1


def test_commands_for_another_system_are_ignored() -> None:
    b = Bench()
    replies = b.send(0, b.gcs.command_long_encode(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    assert replies == [] and b.em.vehicles[0].counters.foreign == 1


def test_arming_refused_until_position_ready_then_accepted() -> None:
    b = Bench(ready=2.0)
    assert b.command(0, 400, 1) == FAILED
    assert "PreArm" in b.em.vehicles[0].statustext[-1]
    b.run(2.0)
    assert b.command(0, 400, 1) == ACCEPTED and b.em.vehicles[0].armed


def test_takeoff_refused_while_disarmed_and_outside_guided() -> None:
    b = Bench()
    b.run(1.0)
    assert b.command(0, 22, 0, 0, 0, 0, 0, 0, 5) == FAILED  # disarmed
    assert b.command(0, 400, 1) == ACCEPTED  # in STABILIZE
    assert b.command(0, 22, 0, 0, 0, 0, 0, 0, 5) == FAILED  # not GUIDED


def test_local_ned_is_relative_to_each_vehicles_home() -> None:
    b = Bench(count=2)
    for i in (0, 1):
        b.airborne(i)
        b.local(i, POS_MASK, pos=(10.0, 0.0, -5.0))
    b.run(20.0)
    for i in (0, 1):
        np.testing.assert_allclose(b.fleet.p[i], b.fleet.home[i] + [0, 10, 5], atol=0.05)
    assert not np.allclose(b.fleet.p[0], b.fleet.p[1])


def test_position_targets_never_time_out() -> None:
    b = Bench(count=1)
    b.airborne(0)
    b.local(0, POS_MASK, pos=(0.0, 40.0, -5.0))
    b.run(12.0)  # well past GUID_TIMEOUT
    assert b.fleet.p[0, 0] > b.fleet.home[0, 0] + 20.0


def test_offset_and_body_frames() -> None:
    b = Bench(count=1)
    b.airborne(0)
    start = b.fleet.p[0].copy()
    b.local(0, POS_MASK, pos=(5.0, 0.0, 0.0), frame=7)  # LOCAL_OFFSET_NED: 5 m north of here
    b.run(15.0)
    np.testing.assert_allclose(b.fleet.p[0], start + np.array([0, 5, 0]), atol=0.05)
    # Face east (yaw 90°), then fly "forward" in BODY_NED: the vehicle goes east.
    b.local(0, POS_MASK & ~fl_yaw(), pos=(0.0, 0.0, 0.0), frame=7, yaw=math.pi / 2)
    b.local(0, VEL_MASK, vel=(2.0, 0.0, 0.0), frame=8)
    b.run(2.0)
    assert b.fleet.v[0, 0] > 1.8 and abs(b.fleet.v[0, 1]) < 0.05


def fl_yaw() -> int:
    return 1 << 10


@pytest.mark.parametrize(
    "bad",
    [
        {"mask": 0b110111111110},  # only x of the position ignored: partial group
        {"mask": VEL_MASK, "vel": (math.nan, 0.0, 0.0)},
        {"mask": VEL_MASK, "frame": 12},  # unsupported frame
        {"mask": VEL_MASK | (1 << 9)},  # force
    ],
)
def test_bad_setpoints_brake_to_hold(bad: dict[str, object]) -> None:
    b = Bench(count=1)
    b.airborne(0)
    b.local(0, VEL_MASK, vel=(2.0, 0.0, 0.0))
    b.run(2.0)
    assert b.speed(0) > 1.9
    b.local(0, **bad)  # type: ignore[arg-type]
    b.run(2.0)
    assert b.speed(0) < 0.05
    assert b.em.vehicles[0].setpoints_rejected == 1


def test_velocity_timeout_is_guid_timeout_param() -> None:
    b = Bench(count=1)
    b.airborne(0)
    b.send(0, b.gcs.param_set_encode(1, 1, b"GUID_TIMEOUT", 1.0, 9))
    b.local(0, VEL_MASK, vel=(0.0, 2.0, 0.0))
    b.run(0.9)
    assert b.speed(0) > 1.8
    took = b.run_until(lambda: b.speed(0) < 0.05, 5.0)
    assert took < 1.8


def test_setpoints_ignored_outside_guided_and_for_other_systems() -> None:
    b = Bench(count=2)
    b.run(1.0)
    v = b.em.vehicles[0]
    b.local(0, VEL_MASK, vel=(1.0, 0.0, 0.0))
    assert v.setpoints_ignored == 1  # STABILIZE
    b.airborne(0)
    b.local(0, VEL_MASK, vel=(3.0, 0.0, 0.0), sysid=2)
    b.run(1.0)
    assert b.speed(0) < 0.1 and v.counters.foreign == 1


def test_velocity_plus_acceleration_feeds_forward() -> None:
    b = Bench(count=1)
    b.airborne(0)
    b.local(0, VEL_ACC_MASK, vel=(0.0, 0.0, 0.0), acc=(0.0, 2.0, 0.0))
    b.run(2.0)
    tau = b.fleet.model.time_constant
    assert b.fleet.v[0, 0] == pytest.approx(tau * 2.0, abs=0.02)  # v* = v_cmd + τ a_ff
    b.local(0, ACC_MASK, acc=(1.0, 0.0, 0.0))  # acceleration only: north at ~1 m/s²
    v0 = b.fleet.v[0, 1]
    b.run(1.0)
    assert b.fleet.v[0, 1] - v0 == pytest.approx(1.0, abs=0.15)


def test_global_int_setpoint_relative_altitude() -> None:
    b = Bench(count=1)
    b.airborne(0)
    em = b.em
    lat, lon = em.geo.home_lat[0], em.geo.home_lon[0]
    b.send(
        0,
        b.gcs.set_position_target_global_int_encode(
            0, 1, 1, 6, POS_MASK, int(lat * 1e7), int((lon + 1e-4) * 1e7), 8.0,
            0, 0, 0, 0, 0, 0, 0, 0,
        ),
    )  # fmt: skip
    b.run(20.0)
    east = 1e-4 * math.pi / 180 * 6378137.0 * math.cos(math.radians(lat))
    np.testing.assert_allclose(b.fleet.p[0] - b.fleet.home[0], [east, 0, 8.0], atol=0.1)


def test_land_and_rtl() -> None:
    b = Bench(count=1)
    b.airborne(0, alt=10.0)
    b.local(0, POS_MASK, pos=(30.0, 0.0, -10.0))
    b.run(15.0)
    assert b.command(0, 20) == ACCEPTED and b.em.vehicles[0].mode_name == "RTL"
    b.run_until(lambda: not b.em.vehicles[0].armed, 120)
    np.testing.assert_allclose(b.fleet.p[0], b.fleet.home[0], atol=0.25)
    assert b.height(0) == 0.0


def test_px4_offboard_needs_a_stream_and_fails_safe() -> None:
    b = Bench("px4", count=1)
    v = b.em.vehicles[0]
    b.run(1.0)
    assert b.command(0, 400, 1) == ACCEPTED
    assert b.command(0, 176, 1, 6) == TEMP_REJECTED  # no setpoints yet
    for _ in range(3):
        b.local(0, VEL_MASK, vel=(0.0, 0.0, -1.0))
        b.run(0.1)
    assert b.command(0, 176, 1, 6) == ACCEPTED and v.mode == 6 << 16
    # Offboard-loss action 4 = land; integer params are bytewise on PX4, echoed.
    wire = struct.unpack("<f", struct.pack("<i", 4))[0]
    echo = b.send(0, b.gcs.param_set_encode(1, 1, b"COM_OBL_RC_ACT", wire, 6))
    assert echo[0].get_type() == "PARAM_VALUE" and echo[0].param_value == wire
    for _ in range(20):
        b.local(0, VEL_MASK, vel=(0.0, 0.0, -1.0))
        b.run(0.1)
    assert b.height(0) > 1.0
    took = b.run_until(lambda: v.mode_name == "AUTO.LAND", 5.0)
    assert 0.8 < took <= 1.05  # COM_OF_LOSS_T = 1 s after the last setpoint
    b.run_until(lambda: not v.armed, 30)


def test_px4_takeoff_altitude_from_param_and_modes() -> None:
    b = Bench("px4", count=1)
    v = b.em.vehicles[0]
    echo = b.send(0, b.gcs.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 7.5, 9))
    assert echo[0].param_id == "MIS_TAKEOFF_ALT" and echo[0].param_value == 7.5
    b.run(1.0)
    assert b.command(0, 400, 1) == ACCEPTED
    assert b.command(0, 22, math.nan, 0, 0, math.nan, math.nan, math.nan, math.nan) == ACCEPTED
    assert v.mode_name == "AUTO.TAKEOFF"
    b.run_until(lambda: v.mode_name == "AUTO.LOITER", 30)
    assert b.height(0) == pytest.approx(7.5, abs=0.25)
    hb = b.em.vehicles[0]
    assert hb.mode == fl.px4_mode(4, 3)


def test_param_list_read_and_mission_count() -> None:
    b = Bench()
    values = b.send(0, b.gcs.param_request_list_encode(1, 1))
    names = [p.param_id for p in values]
    assert "GUID_TIMEOUT" in names and all(p.param_count == len(values) for p in values)
    read = b.send(0, b.gcs.param_request_read_encode(1, 1, b"GUID_TIMEOUT", -1))
    assert read[0].param_value == 3.0
    count = b.send(0, b.gcs.mission_request_list_encode(1, 1, 0))
    assert count[0].get_type() == "MISSION_COUNT" and count[0].count == 1  # home, item 0
    assert (count[0].target_system, count[0].target_component) == (255, 190)


def test_message_interval_and_request_message() -> None:
    b = Bench()
    v = b.em.vehicles[0]
    assert list(v.streams) == [fl.HEARTBEAT]  # ArduPilot: nothing else until asked
    assert b.command(0, 511, fl.GLOBAL_POSITION_INT, 100_000) == ACCEPTED
    assert v.streams[fl.GLOBAL_POSITION_INT] == pytest.approx(0.1)
    b.run(1.0)
    sent = v.due(b.fleet.t + 0.1)
    assert {m.get_msgId() for m in sent} >= {fl.GLOBAL_POSITION_INT}
    assert b.command(0, 511, fl.GLOBAL_POSITION_INT, -1) == ACCEPTED
    assert fl.GLOBAL_POSITION_INT not in v.streams
    replies = b.send(0, b.gcs.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))
    assert [r.get_type() for r in replies] == ["AUTOPILOT_VERSION", "COMMAND_ACK"]
    assert replies[0].capabilities & 128 and replies[0].capabilities & 8192
    assert b.command(0, 512, 9999) == FAILED
    assert b.command(0, 520, 1) == ACCEPTED


def test_heartbeat_encoding_per_flavour() -> None:
    from sim_vehicle.telemetry import heartbeat

    for flavour, autopilot in (("ardupilot", 3), ("px4", 12)):
        b = Bench(flavour, count=1)
        v = b.em.vehicles[0]
        b.run(1.0)
        b.command(0, 400, 1)
        hb = heartbeat(v, b.fleet.t)
        assert hb.autopilot == autopilot and hb.type == 2
        assert hb.base_mode & 1 and hb.base_mode & 128
    assert fl.px4_mode(fl.PX4_MAIN_AUTO, fl.PX4_AUTO_LAND) == (4 << 16) | (6 << 24)
    assert fl.ARDUPILOT.mode_number("GUIDED") == 4 and fl.ARDUPILOT.mode_number("BRAKE") == 17


def test_ardupilot_ignores_setpoints_while_landed() -> None:
    b = Bench(count=1)
    b.run(1.0)
    assert b.command(0, 176, 1, 4) == ACCEPTED and b.command(0, 400, 1) == ACCEPTED
    b.local(0, VEL_MASK, vel=(0.0, 0.0, -2.0))  # climb, but landed: needs NAV_TAKEOFF
    b.run(1.0)
    assert b.height(0) == 0.0 and b.em.vehicles[0].setpoints_ignored == 1


def test_ardupilot_setpoint_before_liftoff_cancels_the_takeoff_and_disarms() -> None:
    """As ArduCopter: a velocity setpoint right after NAV_TAKEOFF's ACK (before the vehicle
    has left the ground) cancels the take-off; velocity control keeps a landed vehicle on
    the ground, and it disarms after DISARM_DELAY. Sent after lift-off, it is flown."""
    b = Bench(count=2)
    b.run(1.0)
    for i in (0, 1):
        assert b.command(i, 176, 1, 4) == ACCEPTED and b.command(i, 400, 1) == ACCEPTED
        assert b.command(i, 22, 0, 0, 0, 0, 0, 0, 3) == ACCEPTED
    b.local(0, VEL_MASK, vel=(0.0, 0.0, -1.0))  # climb at once: vehicle 0 stays landed
    b.run_until(lambda: b.height(1) > 1.0, 5.0)
    b.local(1, VEL_MASK, vel=(1.0, 0.0, 0.0))  # in the air: flown
    b.run(2.0)
    assert b.height(0) < 0.05 and b.em.vehicles[0].armed
    assert b.height(1) > 1.0 and b.fleet.v[1, 1] > 0.5  # north 1 m/s (ENU y)
    b.run(b.em.vehicles[0].auto_disarm_delay())
    assert not b.em.vehicles[0].armed and b.em.vehicles[1].armed


def test_command_int_takeoff_and_set_mode_message() -> None:
    b = Bench(count=1)
    b.run(1.0)
    v = b.em.vehicles[0]
    replies = b.send(0, b.gcs.set_mode_encode(1, 1, 4))
    assert replies[0].get_type() == "COMMAND_ACK" and replies[0].result == ACCEPTED
    assert v.mode_name == "GUIDED" and b.command(0, 400, 1) == ACCEPTED
    replies = b.send(
        0, b.gcs.command_int_encode(1, 1, 6, 22, 0, 0, 0, 0, 0, 0, 0, 0, 6.0)
    )  # GLOBAL_RELATIVE_ALT_INT frame, z = 6 m above home
    assert replies[-1].command == 22 and replies[-1].result == ACCEPTED
    b.run_until(lambda: not v.taking_off, 30)
    assert b.height(0) == pytest.approx(6.0, abs=0.25)


def test_request_data_stream_start_and_stop() -> None:
    b = Bench(count=1)
    v = b.em.vehicles[0]
    b.send(0, b.gcs.request_data_stream_encode(1, 1, 6, 5, 1))  # POSITION at 5 Hz
    assert v.streams[fl.GLOBAL_POSITION_INT] == pytest.approx(0.2)
    assert v.streams[fl.LOCAL_POSITION_NED] == pytest.approx(0.2)
    b.send(0, b.gcs.request_data_stream_encode(1, 1, 6, 0, 0))
    assert set(v.streams) == {fl.HEARTBEAT}


def test_px4_body_velocity_in_offboard() -> None:
    b = Bench("px4", count=1)
    v = b.em.vehicles[0]
    b.run(1.0)
    assert b.command(0, 400, 1) == ACCEPTED
    assert b.command(0, 22, 0, 0, 0, 0, 0, 0, 5.0) == ACCEPTED
    b.run_until(lambda: v.mode_name == "AUTO.LOITER", 30)
    b.fleet.heading[0] = math.pi  # facing south
    for _ in range(30):
        b.local(0, VEL_MASK, vel=(1.5, 0.0, 0.0), frame=8)  # BODY_NED forward
        b.run(0.1)
        if v.mode_name != "OFFBOARD" and len(v.sp_times) == 2:
            assert b.command(0, 176, 1, 6) == ACCEPTED
    assert b.fleet.v[0, 1] == pytest.approx(-1.5, abs=0.05)  # south = -y in ENU


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_armed_on_the_ground_without_take_off_disarms_itself(flavour: str) -> None:
    """DISARM_DELAY (ArduPilot) / COM_DISARM_PRFLT (PX4): 10 s armed and idle, then disarm;
    a take-off in time keeps the vehicle armed."""
    b = Bench(flavour, count=2)
    b.run_until(lambda: b.em.vehicles[0].ready(b.fleet.t), 10)
    assert b.command(0, 400, 1) == 0
    waited = b.run_until(lambda: not b.em.vehicles[0].armed, 15)
    assert 9.9 <= waited <= 10.1
    assert "Disarming: no take-off" in b.em.vehicles[0].statustext
    if flavour == "ardupilot":
        b.airborne(1, alt=3.0)  # armed, took off within the delay
        b.run(12.0)
        assert b.em.vehicles[1].armed


def _reposition(
    b: Bench, north_m: float, height: float, change_mode: bool, amsl: bool = False
) -> int:
    """COMMAND_INT DO_REPOSITION north_m north of vehicle 0's home, height m above it (in
    MAV_FRAME_GLOBAL_INT with amsl, else MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)."""
    g = b.em.vehicles[0].geo
    lat = float(g.home_lat[0]) + north_m / 111_320.0
    frame, z = (5, float(g.home_alt[0]) + height) if amsl else (6, height)
    replies = b.send(
        0,
        b.gcs.command_int_encode(
            1, 1, frame, 192, 0, 0, -1, float(change_mode), 0, math.nan,
            round(lat * 1e7), round(float(g.home_lon[0]) * 1e7), z,
        ),
    )  # fmt: skip
    (ack,) = [r for r in replies if r.get_type() == "COMMAND_ACK"]
    return int(ack.result)


def test_ardupilot_reposition_needs_guided_or_the_change_mode_flag() -> None:
    """ArduCopter: DENIED outside GUIDED without MAV_DO_REPOSITION_FLAGS_CHANGE_MODE; with it
    the vehicle switches to GUIDED and flies there (a position target: no timeout)."""
    b = Bench(count=1)
    b.airborne(0)
    v = b.em.vehicles[0]
    assert b.command(0, 176, 1, 5) == ACCEPTED and v.mode_name == "LOITER"
    assert _reposition(b, 12.0, 8.0, change_mode=False) == 2  # MAV_RESULT_DENIED
    assert _reposition(b, 12.0, 8.0, change_mode=True) == ACCEPTED and v.mode_name == "GUIDED"
    b.run(20.0)
    home = b.fleet.home[0]
    np.testing.assert_allclose(b.fleet.p[0] - home, [0.0, 12.0, 8.0], atol=0.3)
    assert _reposition(b, 1e7, 8.0, change_mode=True) == 2  # beyond the pole: no such place


def test_px4_reposition_switches_to_hold_and_flies_there() -> None:
    """PX4 1.17: the change-mode flag and MAV_FRAME_GLOBAL(_INT) or nothing (as SITL)."""
    b = Bench(flavour="px4", count=1)
    b.run(1.0)
    v = b.em.vehicles[0]
    assert b.command(0, 400, 1) == ACCEPTED
    assert b.command(0, 22, math.nan, 0, 0, math.nan, math.nan, math.nan, math.nan) == ACCEPTED
    b.run_until(lambda: v.mode_name == "AUTO.LOITER", 30)
    assert b.command(0, 176, 1, 6) in (ACCEPTED, TEMP_REJECTED)  # OFFBOARD needs a stream
    assert _reposition(b, -9.0, 6.0, change_mode=True) == 9  # a frame PX4 does not take
    assert _reposition(b, -9.0, 6.0, change_mode=False, amsl=True) == UNSUPPORTED
    assert _reposition(b, -9.0, 6.0, change_mode=True, amsl=True) == ACCEPTED
    assert v.mode_name == "AUTO.LOITER"
    b.run(20.0)
    np.testing.assert_allclose(b.fleet.p[0] - b.fleet.home[0], [0.0, -9.0, 6.0], atol=0.3)


def test_ardupilot_guided_mission_item_flies_there_in_guided_only() -> None:
    """MAVProxy's `guided LAT LON ALT`: MISSION_ITEM_INT with current = 2, ACK'd."""
    b = Bench(count=1)
    b.airborne(0)
    g = b.em.vehicles[0].geo
    x, y = round(float(g.home_lat[0]) * 1e7) + 900, round(float(g.home_lon[0]) * 1e7)
    item = b.gcs.mission_item_int_encode(1, 1, 0, 6, 16, 2, 0, 0, 0, 0, 0, x, y, 7.0, 0)
    (ack,) = b.send(0, item)
    assert ack.get_type() == "MISSION_ACK" and ack.type == 0
    b.run(20.0)
    assert b.fleet.p[0, 1] - b.fleet.home[0, 1] == pytest.approx(10.0, abs=0.3)  # 900e-7 deg
    assert b.height(0) == pytest.approx(7.0, abs=0.3)
    assert b.command(0, 176, 1, 5) == ACCEPTED  # LOITER: not GUIDED, refused
    (ack,) = b.send(0, item)
    assert ack.type == 1  # MAV_MISSION_ERROR


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_mission_fence_and_rally_lists_upload_download_and_clear(flavour: str) -> None:
    """The mission protocol as each autopilot answers it (tests/sitl/test_mission_protocol.py
    holds the emulator against SITL): every item asked for, ACCEPTED, read back; ArduPilot
    asks with MISSION_REQUEST, keeps home as the mission's item 0 (fresh: one item) and gives
    the items back in the frames without _INT; a list type that does not exist is
    UNSUPPORTED; an item out of turn is asked for again."""
    b = Bench(flavour=flavour, count=1)
    b.run(1.0)
    ardupilot = flavour == "ardupilot"
    request = "MISSION_REQUEST" if ardupilot else "MISSION_REQUEST_INT"
    (fresh,) = b.send(0, b.gcs.mission_request_list_encode(1, 1, 0))
    assert fresh.count == (1 if ardupilot else 0)
    for kind in (0, 1, 2):
        (req,) = b.send(0, b.gcs.mission_count_encode(1, 1, 3, kind))
        assert (req.get_type(), req.seq, req.mission_type) == (request, 0, kind)
        for seq in range(3):
            item = b.gcs.mission_item_int_encode(
                1, 1, seq, 6, 16, 0, 1, 0, 0, 0, 0, 100 + seq, 200, 5.0 + seq, kind
            )
            if seq == 1:  # a repeat of item 0 first: item 1 is asked for again
                (again,) = b.send(0, b.gcs.mission_item_int_encode(
                    1, 1, 0, 6, 16, 0, 1, 0, 0, 0, 0, 100, 200, 5.0, kind))  # fmt: skip
                assert (again.get_type(), again.seq) == (request, 1)
            (reply,) = b.send(0, item)
        assert (reply.get_type(), reply.type, reply.mission_type) == ("MISSION_ACK", 0, kind)
        (count,) = b.send(0, b.gcs.mission_request_list_encode(1, 1, kind))
        assert count.count == 3
        items = [b.send(0, b.gcs.mission_request_int_encode(1, 1, k, kind))[0] for k in range(3)]
        first = 1 if ardupilot and kind == 0 else 0  # ArduPilot: item 0 is home
        assert [(i.x, i.z) for i in items[first:]] == [(100 + k, 5.0 + k) for k in range(first, 3)]
        assert {i.frame for i in items[first:]} == {3 if ardupilot else 6}
        (ack,) = b.send(0, b.gcs.mission_clear_all_encode(1, 1, kind))
        assert ack.type == 0
        (count,) = b.send(0, b.gcs.mission_request_list_encode(1, 1, kind))
        assert count.count == 0
    (ack,) = b.send(0, b.gcs.mission_count_encode(1, 1, 2, 7))
    assert (ack.get_type(), ack.type) == ("MISSION_ACK", UNSUPPORTED)
