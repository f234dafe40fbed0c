"""`swarm doctor`: the pure checks on hand-made probes, then the whole preflight against the
emulator (ArduPilot TCP layout and PX4 UDP layout, in-process and through the command
line) and against a bus playing the ground station and the agents."""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import struct
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.cli import main
from sim_vehicle.emulator import Emulator, EmulatorConfig
from sim_vehicle.vehicle import VehicleOptions
from tests.agent.support import Centre, publish_formation, serving
from tests.netutil import free_port, free_port_block, zenoh_endpoint
from vehicle_link import doctor
from vehicle_link.bus import keys
from vehicle_link.bus.schema import VehicleState, bus_clock
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.doctor import (
    BUS,
    BusProbe,
    Check,
    Needs,
    Status,
    VehicleProbe,
    bus_checks,
    judge_param,
    vehicle_checks,
)
from vehicle_link.doctor_command import Target, diagnose, needs_of
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mavlink_io import RESULT_TIMEOUT, LinkConfig
from vehicle_link.mission.loader import (
    load_scenario,
    parse_scenario,
    scenario_source,
    with_defaults,
)

pytestmark = pytest.mark.timeout(120)
MISSION = "paper-1"
NEEDS = Needs(rates={"GLOBAL_POSITION_INT": 20.0, "SYS_STATUS": 2.0}, control_rate=20.0, t_cmd=1.0)
KEY = bytes(range(32))


def rows(checks: list[Check], vehicle: int | str) -> dict[str, Check]:
    return {c.name: c for c in checks if c.vehicle == vehicle}


# --- the pure checks -----------------------------------------------------------------------
def _heartbeat(autopilot: int, mav_type: int = 2, custom_mode: int = 0) -> object:
    return mavlink.MAVLink_heartbeat_message(mav_type, autopilot, 1 | 8 | 16, custom_mode, 3, 3)


def _probe(autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, **fields: object) -> VehicleProbe:
    probe = VehicleProbe(1, "tcp:127.0.0.1:5760", heartbeat=_heartbeat(autopilot), sysid=1)
    probe.commands["AUTOPILOT_VERSION"] = 0
    for name, value in fields.items():
        setattr(probe, name, value)
    return probe


@pytest.mark.parametrize(
    ("name", "value", "status"),
    [
        ("GUID_TIMEOUT", 3.0, Status.PASS),  # ArduCopter's default with t_cmd = 1 s
        ("GUID_TIMEOUT", 30.0, Status.WARN),  # flies the last velocity for 30 s
        ("GUID_TIMEOUT", 0.1, Status.WARN),  # brakes between 20 Hz setpoints
        ("FS_GCS_ENABLE", 0, Status.WARN),
        ("FS_GCS_ENABLE", 5, Status.PASS),
        ("COM_OF_LOSS_T", 1.0, Status.PASS),
        ("COM_OF_LOSS_T", 2.5, Status.WARN),
        ("COM_OBL_RC_ACT", 4, Status.PASS),
        ("COM_OBL_RC_ACT", 5, Status.PASS),
        ("COM_OBL_RC_ACT", 6, Status.WARN),  # terminate
        ("COM_OBL_RC_ACT", 2, Status.WARN),  # manual: needs a pilot
        ("COM_OBL_RC_ACT", 0, Status.WARN),  # PX4's default: position mode, without RC RTL
        ("COM_OBL_RC_ACT", 3, Status.WARN),  # RTL
        ("MAV_GCS_SYSID", 250, Status.PASS),  # the agent's system id
        ("MAV_GCS_SYSID", 255, Status.WARN),  # ArduPilot's default
        ("SYSID_MYGCS", 250, Status.PASS),
        ("SYSID_MYGCS", 255, Status.WARN),
    ],
)
def test_failsafe_parameter_verdicts(name: str, value: float, status: Status) -> None:
    assert judge_param(name, value, NEEDS)[0] is status


def test_an_offboard_loss_that_returns_says_so() -> None:
    """PX4's default COM_OBL_RC_ACT 0 (position mode) needs RC: without it PX4 returns,
    every vehicle climbing to RTL_RETURN_ALT on its way to its own home."""
    for value in (0, 3):
        status, detail = judge_param("COM_OBL_RC_ACT", value, NEEDS)
        assert status is Status.WARN
        assert "climbs to RTL_RETURN_ALT (30 m by default)" in detail and "own home" in detail
    assert "without RC PX4 returns instead" in judge_param("COM_OBL_RC_ACT", 0, NEEDS)[1]


def test_the_gcs_system_id_is_read_under_either_name() -> None:
    """MAV_GCS_SYSID (newer ArduPilot) or SYSID_MYGCS (older), whichever the vehicle
    answers for; it must be the agent's system id (250), or the GCS failsafe watches
    another ground station."""
    int32 = mavlink.MAV_PARAM_TYPE_INT32

    def row(params: dict[str, tuple[float, int] | None]) -> Check:
        checks = vehicle_checks(_probe(params=params), NEEDS)
        return next(c for c in checks if "SYSID" in c.name)

    newer = row({"MAV_GCS_SYSID": (250.0, int32), "SYSID_MYGCS": None})
    assert (newer.name, newer.status, newer.value) == ("MAV_GCS_SYSID", Status.PASS, 250.0)
    older = row({"MAV_GCS_SYSID": None, "SYSID_MYGCS": (255.0, int32)})
    assert (older.name, older.status) == ("SYSID_MYGCS", Status.WARN)
    assert "agent's system id 250" in older.detail and "another ground station" in older.detail
    neither = row({"MAV_GCS_SYSID": None, "SYSID_MYGCS": None})
    assert (neither.name, neither.status) == ("MAV_GCS_SYSID / SYSID_MYGCS", Status.WARN)


@pytest.mark.parametrize(
    ("autopilot", "profile", "status", "said"),
    [
        (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, None, Status.WARN, 'profile = "arducopter-sitl"'),
        (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "arducopter-sitl", Status.PASS, "<= 1"),
        (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4-sih", Status.WARN, "rings on it"),
        (mavlink.MAV_AUTOPILOT_PX4, None, Status.WARN, 'profile = "px4-sih"'),
        (mavlink.MAV_AUTOPILOT_PX4, "px4-sih", Status.PASS, "<= 1"),
        (mavlink.MAV_AUTOPILOT_PX4, "arducopter-sitl", Status.WARN, "another autopilot"),
    ],
)
def test_the_missions_gains_are_judged_against_the_autopilots_response(
    autopilot: int, profile: str | None, status: Status, said: str
) -> None:
    """paper-1's gains as flown (K = 40 1/s for the point mass; fitted to a profile's dead
    time otherwise) against the dead time measured on the autopilot's SITL: the sphere
    loop K·(T + 2 d) must stay <= 1 there (the formation that came within 0.18 m passed
    every other row)."""
    text = scenario_source(MISSION)[0]
    if profile is not None:
        text = with_defaults(text, {"vehicle": {"profile": profile}})
    needs = needs_of(parse_scenario(text, MISSION), None)
    (row,) = [c for c in vehicle_checks(_probe(autopilot), needs) if c.name == "velocity response"]
    assert row.status is status and said in row.detail, row
    assert row.value is not None
    if profile is None:  # 40 1/s · (0.02 + 2 d) s
        d = 0.5 if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA else 0.2
        assert row.value == pytest.approx(40.0 * (0.02 + 2 * d))


@pytest.mark.parametrize(
    ("autopilot", "gain", "status", "said"),
    [
        (mavlink.MAV_AUTOPILOT_PX4, 0.95, Status.PASS, "MPC_XY_P 0.95 1/s <= 1 1/s, anchor 1 m"),
        (mavlink.MAV_AUTOPILOT_PX4, 2.0, Status.WARN, "up to 2 m/s off its enveloped setpoint"),
        (mavlink.MAV_AUTOPILOT_PX4, None, Status.WARN, "MPC_XY_P not read back"),
        (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, None, Status.WARN, "not measured on this"),
    ],
)
def test_anchored_setpoints_are_judged_against_the_position_loop(
    autopilot: int, gain: float | None, status: Status, said: str
) -> None:
    """A mission whose setpoints carry a position (the px4-sih profile's anchor of 1 m):
    the agent keeps what PX4 flies on them within the envelope for a position loop of 1
    1/s; a stiffer MPC_XY_P is said, as is an autopilot the anchor was not fitted to."""
    text = with_defaults(scenario_source(MISSION)[0], {"vehicle": {"profile": "px4-sih"}})
    needs = needs_of(parse_scenario(text, MISSION), None)
    assert needs.anchor == 1.0
    params = {} if gain is None else {"MPC_XY_P": (gain, mavlink.MAV_PARAM_TYPE_REAL32)}
    checks = vehicle_checks(_probe(autopilot, params=params), needs)
    (row,) = [c for c in checks if c.name == "anchored setpoints"]
    assert row.status is status and said in row.detail, row
    plain = needs_of(parse_scenario(scenario_source(MISSION)[0], MISSION), None)
    assert not [c for c in vehicle_checks(_probe(autopilot), plain) if c.name == row.name]


def test_integer_parameters_are_decoded_as_the_autopilot_encodes_them() -> None:
    wire = struct.unpack("<f", struct.pack("<i", 4))[0]  # PX4: the int's bytes in the float
    assert doctor.param_value(wire, mavlink.MAV_PARAM_TYPE_INT32, bytewise=True) == 4.0
    assert doctor.param_value(4.0, mavlink.MAV_PARAM_TYPE_INT32, bytewise=False) == 4.0
    assert doctor.param_value(0.5, mavlink.MAV_PARAM_TYPE_REAL32, bytewise=True) == 0.5
    px4 = _probe(mavlink.MAV_AUTOPILOT_PX4, params={"COM_OBL_RC_ACT": (wire, 6)})
    assert rows(vehicle_checks(px4, NEEDS), 1)["COM_OBL_RC_ACT"].value == 4.0


def test_stream_rates_pass_warn_and_fail_against_what_the_agent_needs() -> None:
    assert doctor.measured_rate([0.0, 0.05, 0.1, 0.15]) == pytest.approx(20.0)
    assert doctor.measured_rate([1.0]) is None
    probe = _probe(streams_asked=True, window=2.0)
    for rate, status in ((19.5, Status.PASS), (14.0, Status.WARN), (5.0, Status.FAIL)):
        probe.rates = {"GLOBAL_POSITION_INT": rate, "SYS_STATUS": 1.2}
        got = rows(vehicle_checks(probe, NEEDS), 1)
        assert got["GLOBAL_POSITION_INT rate"].status is status
        assert got["SYS_STATUS rate"].status is Status.WARN  # slow, but not essential
    probe.rates = {"GLOBAL_POSITION_INT": None, "SYS_STATUS": None}
    got = rows(vehicle_checks(probe, NEEDS), 1)
    assert got["GLOBAL_POSITION_INT rate"].status is Status.FAIL
    assert got["SYS_STATUS rate"].status is Status.FAIL


def test_the_setpoint_mode_is_looked_up_in_the_vehicle_types_mode_map() -> None:
    copter = _probe()
    assert doctor.check_offboard_mode(copter).status is Status.PASS
    plane = _probe(heartbeat=_heartbeat(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mav_type=1))
    check = doctor.check_offboard_mode(plane)  # ArduPlane's GUIDED is 15, the agent sends 4
    assert check.status is Status.FAIL and "15" in check.detail
    px4 = _probe(mavlink.MAV_AUTOPILOT_PX4)
    assert doctor.check_offboard_mode(px4).name == "OFFBOARD mode"
    assert doctor.check_offboard_mode(px4).status is Status.PASS


def test_gps_and_estimate_from_what_the_autopilot_reports() -> None:
    def gps(fix: int) -> object:
        return mavlink.MAVLink_gps_raw_int_message(0, fix, 0, 0, 0, 80, 120, 0, 0, 12)

    assert doctor.check_gps(_probe(gps=gps(3))).status is Status.PASS
    assert doctor.check_gps(_probe(gps=gps(1))).status is Status.FAIL
    assert doctor.check_gps(_probe()).detail.startswith("not reported")
    good = 1 | 2 | 4 | 8 | 16 | 32
    ekf = mavlink.MAVLink_ekf_status_report_message(good, 0, 0, 0, 0, 0)
    assert doctor.check_estimate(_probe(estimator=ekf)).status is Status.PASS
    glitch = mavlink.MAVLink_ekf_status_report_message(good | 32768, 0, 0, 0, 0, 0)
    assert "GPS glitching" in doctor.check_estimate(_probe(estimator=glitch)).detail
    sensors = 32 | 2097152 | 268435456
    sick = mavlink.MAVLink_sys_status_message(
        sensors, sensors, 2097152, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    check = doctor.check_estimate(_probe(sys_status=sick))
    assert check.status is Status.FAIL and "GPS, pre-arm checks not healthy" in check.detail
    unreported = doctor.check_estimate(_probe())
    assert unreported.status is Status.WARN and unreported.detail.startswith("not reported")


def test_px4_at_rest_has_a_good_estimate() -> None:
    """PX4 at rest reports ESTIMATOR_STATUS flags 1023: every good flag and
    ESTIMATOR_CONST_POS_MODE (128). Only GPS glitch (1024), accelerometer error (2048) or a
    missing needed flag fail."""

    def estimate(flags: int) -> Check:
        status = mavlink.MAVLink_estimator_status_message(0, flags, 0, 0, 0, 0, 0, 0, 0, 0)
        return doctor.check_estimate(_probe(mavlink.MAV_AUTOPILOT_PX4, estimator=status))

    at_rest = estimate(1023)
    assert at_rest.status is Status.PASS and at_rest.value == 1023.0
    assert "GPS glitch" in estimate(1023 | 1024).detail
    assert estimate(1023 | 2048).detail == "ESTIMATOR_STATUS: accelerometer error"
    no_position = estimate(1 | 2 | 4 | 32 | 128)  # constant position mode, no aiding
    assert no_position.status is Status.FAIL
    assert no_position.detail == "ESTIMATOR_STATUS: no absolute horizontal position"


def test_signing_verdicts() -> None:
    def signing(**fields: Any) -> Check | None:
        return doctor.check_signing(_probe(**fields))

    assert signing().status is Status.PASS  # type: ignore[union-attr]
    unanswered = {"AUTOPILOT_VERSION": RESULT_TIMEOUT}
    refused = signing(commands=unanswered, heartbeat_signed=True)
    assert refused is not None and refused.status is Status.WARN
    assert "--signing-key" in refused.detail
    keyed = signing(key_given=True, signature_verified=True, heartbeat_signed=True)
    assert keyed is not None and keyed.status is Status.PASS
    wrong = signing(key_given=True, heartbeat=None, bad_frames=40)
    assert wrong is not None and wrong.status is Status.FAIL
    assert signing(heartbeat=None) is None


def test_a_vehicle_without_heartbeat_has_only_its_failed_heartbeat_row() -> None:
    probe = VehicleProbe(3, "udpin:127.0.0.1:14542", waited=5.0)
    checks = vehicle_checks(probe, NEEDS)
    assert [(c.name, c.status) for c in checks] == [("heartbeat", Status.FAIL)]
    assert doctor.exit_status(checks) == 1


def test_bus_verdicts() -> None:
    assert bus_checks(None, MISSION, 1.0)[0].status is Status.WARN
    unreachable = BusProbe(("tcp/127.0.0.1:9",), error="Unable to connect")
    assert [c.status for c in bus_checks(unreachable, MISSION, 1.0)] == [Status.FAIL]
    fine = BusProbe(
        ("tcp/127.0.0.1:7447",),
        peers=1,
        gcs_present=True,
        command_offsets=[-1.0, -2.0, -1.5],
        state_offsets={1: [-3.0], 2: [-250.0, -260.0]},
        window=2.0,
    )
    got = rows(bus_checks(fine, MISSION, 1.0), BUS)
    assert got["session"].status is Status.PASS
    assert got["gcs presence"].status is Status.PASS
    assert got["gcs clock"].status is Status.PASS
    assert got["agent clocks"].status is Status.WARN and got["agent clocks"].value == -255.0
    assert doctor.judge_offset(600.0, 1.0) is Status.FAIL


# --- against the emulator, in-process -------------------------------------------------------
def _targets(urls: list[str], key: bytes | None = None) -> list[Target]:
    return [Target(i + 1, LinkConfig(url, signing_key=key)) for i, url in enumerate(urls)]


def _absent(flavour: str) -> str:
    """A connection string where no vehicle answers."""
    kind = socket.SOCK_STREAM if flavour == "ardupilot" else socket.SOCK_DGRAM
    return LAYOUTS[flavour][0].format(port=free_port(kind))


async def _doctor_emulator(flavour: str) -> list[Check]:
    async with serving(flavour, count=2) as (fleet, urls):
        emulator = fleet.emulator
        setpoints: list[object] = []
        for vehicle in emulator.vehicles:
            vehicle.on_setpoint = lambda _t, s: setpoints.append(s)
        modes = [v.mode for v in emulator.vehicles]
        needs = needs_of(load_scenario(MISSION), None)
        checks = await diagnose(_targets([*urls, _absent(flavour)]), needs, None, MISSION, 1.5)
        # The doctor never moves a vehicle: no setpoint, no mode change, nothing armed.
        assert setpoints == []
        assert [v.mode for v in emulator.vehicles] == modes
        assert not emulator.fleet.armed.any()
        return checks


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_emulated_vehicles_pass_and_an_absent_one_fails(flavour: str) -> None:
    checks = asyncio.run(_doctor_emulator(flavour))
    for vid in (1, 2):
        got = rows(checks, vid)
        mode = "GUIDED mode" if flavour == "ardupilot" else "OFFBOARD mode"
        for name in (
            "heartbeat",
            "autopilot",
            "GLOBAL_POSITION_INT rate",
            "SYS_STATUS rate",
            mode,
            "GPS fix",
            "position estimate",
            "signing",
        ):
            assert got[name].status is Status.PASS, got[name]
        assert got["autopilot"].detail.startswith(flavour)
        params = [
            next(got[n] for n in names if n in got) for names in doctor.FAILSAFE_PARAMS[flavour]
        ]
        assert all(p.status is not Status.FAIL for p in params)
        assert params[0].status is Status.PASS  # the stock defaults
    absent = rows(checks, 3)
    assert list(absent) == ["heartbeat"] and absent["heartbeat"].status is Status.FAIL
    assert doctor.exit_status(checks) == 1
    assert doctor.exit_status([c for c in checks if c.vehicle != 3]) == 0


def _set_param(url: str, name: str, value: float) -> float:
    """PARAM_SET through a plain pymavlink client, as a ground station would; the echo."""
    conn = mavutil.mavlink_connection(url, source_system=255)
    try:
        assert conn.wait_heartbeat(timeout=10) is not None
        conn.mav.param_set_send(
            conn.target_system, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32
        )
        echo = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert echo is not None and echo.param_id == name
        return float(echo.param_value)
    finally:
        conn.close()


async def _set_by_a_ground_station() -> tuple[list[Check], list[Check]]:
    """The doctor on the stock parameters, then after a ground station set a risky
    GUID_TIMEOUT and the agent's system id as the GCS to watch."""
    async with serving("ardupilot") as (_, urls):
        stock = await diagnose(_targets(urls), NEEDS, None, MISSION, 5.0)
        assert await asyncio.to_thread(_set_param, urls[0], "GUID_TIMEOUT", 30.0) == 30.0
        assert await asyncio.to_thread(_set_param, urls[0], "SYSID_MYGCS", 250.0) == 250.0
        return stock, await diagnose(_targets(urls), NEEDS, None, MISSION, 5.0)


def test_parameters_set_by_a_ground_station_are_read_back() -> None:
    stock, checks = asyncio.run(_set_by_a_ground_station())
    gcs = rows(stock, 1)["SYSID_MYGCS"]  # the emulated 4.6 firmware's name, default 255
    assert gcs.status is Status.WARN and gcs.value == 255.0
    row = rows(checks, 1)["GUID_TIMEOUT"]
    assert row.status is Status.WARN and row.value == 30.0
    assert "30 s" in row.detail
    assert rows(checks, 1)["SYSID_MYGCS"].status is Status.PASS
    assert doctor.exit_status(checks) == 0  # a warning, not a failure


async def _signed(key: bytes | None) -> list[Check]:
    async with serving("ardupilot", signing_key=KEY) as (_, urls):
        return await diagnose(_targets(urls, key), NEEDS, None, MISSION, 3.0)


def test_signing_with_the_key_passes_and_without_it_warns() -> None:
    keyed = rows(asyncio.run(_signed(KEY)), 1)
    assert keyed["signing"].status is Status.PASS
    assert keyed["autopilot"].status is Status.PASS
    unkeyed = rows(asyncio.run(_signed(None)), 1)
    assert unkeyed["heartbeat"].status is Status.PASS  # the vehicle's signed messages arrive
    assert unkeyed["signing"].status is Status.WARN
    assert "--signing-key" in unkeyed["signing"].detail
    assert unkeyed["autopilot"].status is Status.FAIL  # the agent could not command it
    wrong = rows(asyncio.run(_signed(bytes(32))), 1)
    assert wrong["heartbeat"].status is Status.FAIL
    assert wrong["signing"].status is Status.FAIL


# --- the bus --------------------------------------------------------------------------------
async def _publish_states(bus: Bus, skew: float) -> None:
    seq = 0
    while True:
        seq += 1
        state = VehicleState(
            id=1,
            t=bus_clock() + skew,
            seq=seq,
            p=(0.0, 0.0, 0.0),
            v=(0.0, 0.0, 0.0),
            autopilot="ardupilot",
            mode="STABILIZE",
            armed=False,
            status="ready",
        )
        bus.publish(keys.vehicle(MISSION, 1, "state"), state)
        await asyncio.sleep(0.1)


async def _doctor_bus(skew: float) -> list[Check]:
    endpoint = zenoh_endpoint()
    async with Bus(BusConfig(listen=(endpoint,))) as hub:
        hub.declare_presence(keys.gcs_presence(MISSION))
        tasks = [
            asyncio.create_task(publish_formation(hub, MISSION, [1], Centre((0.0, 0.0, 5.0)))),
            asyncio.create_task(_publish_states(hub, skew)),
        ]
        try:
            client = BusConfig(mode="client", connect=(endpoint,))
            return await diagnose([], NEEDS, client, MISSION, 5.0)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)


def test_the_bus_session_presence_and_clocks() -> None:
    got = rows(asyncio.run(_doctor_bus(skew=0.0)), BUS)
    assert [got[n].status for n in ("session", "gcs presence", "gcs clock", "agent clocks")] == [
        Status.PASS
    ] * 4
    assert abs(got["gcs clock"].value or 0.0) < 100.0
    skewed = rows(asyncio.run(_doctor_bus(skew=-2.0)), BUS)  # an agent 2 s behind
    assert skewed["agent clocks"].status is Status.FAIL
    assert skewed["agent clocks"].value == pytest.approx(-2000.0, abs=100.0)


def test_an_unreachable_bus_fails() -> None:
    client = BusConfig(mode="client", connect=(zenoh_endpoint(),))
    checks = asyncio.run(diagnose([], NEEDS, client, MISSION, 1.0))
    assert [(c.name, c.status) for c in checks] == [("session", Status.FAIL)]


# --- the command line -----------------------------------------------------------------------
@contextlib.contextmanager
def emulator_thread(flavour: str, count: int) -> Iterator[int]:
    """`count` emulated vehicles of `flavour` on their own loop in a thread (the command
    line runs its own asyncio loop); yields the layout's base port."""
    kind = socket.SOCK_STREAM if flavour == "ardupilot" else socket.SOCK_DGRAM
    base = free_port_block(count, LAYOUTS[flavour][2], kind)
    config = EmulatorConfig(
        count=count,
        flavour=flavour,
        base_port=base,
        px4_local_base=0,
        vehicle=VehicleOptions(ready_delay=0.5),
    )
    loop = asyncio.new_event_loop()
    stop = asyncio.Event()
    started = threading.Event()

    async def run() -> None:
        emulator = Emulator(config)
        await emulator.start()
        started.set()
        try:
            await emulator.serve(stop)
        finally:
            await emulator.close()

    thread = threading.Thread(target=loop.run_until_complete, args=(run(),), daemon=True)
    thread.start()
    try:
        assert started.wait(10), "the emulator did not start"
        yield base
    finally:
        loop.call_soon_threadsafe(stop.set)
        thread.join(10)
        loop.close()


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_swarm_doctor_json_over_the_layout(
    flavour: str, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["doctor", "--mission", MISSION, "--layout", flavour, "--count", "2", "--json"]
    with emulator_thread(flavour, 2) as base:
        status = main([*argv, "--base-port", str(base)])
    out = capsys.readouterr().out
    document = json.loads(out)  # stdout is the JSON document only
    assert status == document["exit"] == 0
    assert document["mission"] == MISSION
    assert document["counts"]["fail"] == 0 and document["counts"]["pass"] >= 18
    assert {c["vehicle"] for c in document["checks"]} == {1, 2, "bus"}
    assert document["vehicles"]["2"] == LAYOUTS[flavour][0].format(port=base + LAYOUTS[flavour][2])


def test_swarm_doctor_table_and_a_missing_vehicle_exits_1(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("COLUMNS", "160")
    with emulator_thread("ardupilot", 1) as base:
        status = main(
            ["doctor", "--mission", MISSION, "--mavlink", f"tcp:127.0.0.1:{base}",
             "--mavlink", f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}",
             "--id", "1", "--id", "7", "--timeout", "1"]
        )  # fmt: skip
    out = capsys.readouterr().out
    assert status == 1
    assert "swarm doctor: mission paper-1" in out
    lines = [line for line in out.splitlines() if "│" in line]
    assert any("heartbeat" in line and "pass" in line for line in lines)
    assert any("7" in line and "heartbeat" in line and "fail" in line for line in lines)
    assert out.rstrip().endswith("1 fail")


@pytest.mark.parametrize(
    "argv",
    [
        ["--mavlink", "tcp:127.0.0.1:5760", "--id", "1", "--id", "2"],  # ids and links differ
        ["--mavlink", "tcp:127.0.0.1"],  # not a connection string
        ["--mavlink", "tcp:127.0.0.1:5760", "--mavlink", "tcp:127.0.0.1:5770", "--id", "3",
         "--id", "3"],  # a repeated id
        ["--first", "3", "--count", "2"],  # beyond the mission's four vehicles
        ["--timeout", "0"],
    ],
)  # fmt: skip
def test_bad_input_exits_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["doctor", "--mission", MISSION, *argv]) == 2
    assert capsys.readouterr().err.startswith("swarm: error: --")


def test_an_exposed_key_file_is_bad_input(tmp_path: Path) -> None:
    path = tmp_path / "key"
    path.write_bytes(KEY)
    path.chmod(0o644)
    assert main(["doctor", "--mission", MISSION, "--signing-key", str(path)]) == 2
