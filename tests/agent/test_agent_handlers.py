"""The agent's MAVLink handlers, fed messages as its link decodes them: GLOBAL_POSITION_INT
to its own state, CAMERA_TRACKING_GEO_STATUS to observations on the bus. What no vehicle or
target can be is dropped and counted by (message, reason), never raised."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.agent.support import RecordingBus, agent_config, decoded
from vehicle_link.agent import Agent
from vehicle_link.bus import keys
from vehicle_link.bus.schema import Observation
from vehicle_link.frames import enu_to_geodetic
from vehicle_link.mavlink_io import Message
from vehicle_link.mission.loader import load_scenario

MISSION = "handlers"
SCENARIO = load_scenario("paper-1")
ORIGIN = SCENARIO.origin
#: A point of the mission frame (m, ENU) and where it is (deg, deg, m AMSL).
HERE = np.array([30.0, -40.0, 12.0])
LAT, LON, ALT = (float(x[0]) for x in enu_to_geodetic(HERE[None, :], ORIGIN))


def _agent() -> tuple[Agent, RecordingBus]:
    bus = RecordingBus()
    return Agent(agent_config(1, "tcp:127.0.0.1:5760", MISSION, SCENARIO), bus), bus


def _position(
    lat: float = LAT, lon: float = LON, vx: int = 100, vy: int = -200, vz: int = -50
) -> Message:
    """GLOBAL_POSITION_INT at lat, lon (deg) and ALT, velocity NED in cm/s."""
    return decoded(
        mavlink.MAVLink_global_position_int_message(
            1000, round(lat * 1e7), round(lon * 1e7), round(ALT * 1e3), 12000, vx, vy, vz, 0
        )
    )


def _camera(
    status: int = mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE,
    lat: float = LAT,
    lon: float = LON,
    h_acc: float = 0.75,
    vel_acc: float = 0.2,
    dist: float = 25.0,
) -> Message:
    """CAMERA_TRACKING_GEO_STATUS of a target at lat, lon (deg), ALT, moving 1 m/s north and
    2 m/s east (velocity absent when vel_acc is NaN)."""
    return decoded(
        mavlink.MAVLink_camera_tracking_geo_status_message(
            status, round(lat * 1e7), round(lon * 1e7), ALT, h_acc, math.nan,
            1.0, 2.0, 0.0, vel_acc, dist, math.nan, math.nan,
        )
    )  # fmt: skip


def test_a_position_is_taken_into_the_mission_frame() -> None:
    agent, _ = _agent()
    agent._on_position(_position())
    assert agent.own is not None
    np.testing.assert_allclose(agent.own.p, HERE, atol=0.02)  # degE7, mm resolution
    np.testing.assert_allclose(agent.own.v, (-2.0, 1.0, 0.5))  # NED cm/s -> ENU m/s
    assert agent.drops == {}


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        (dict(lat=0.0, lon=0.0), "no fix"),  # before the first fix
        (dict(lat=ORIGIN.lat + 10.0), "too far"),  # 1100 km: beyond the bus's coordinates
        (dict(lat=0.0, lon=ORIGIN.lon), "too far"),  # the equator, 5300 km
        (dict(lat=95.0), "not a position"),
        (dict(lon=-200.0), "not a position"),
        (dict(vx=30000, vy=-5000), "too fast"),  # 304 m/s
    ],
)
def test_a_position_no_vehicle_can_be_at_is_dropped_and_counted(
    fields: dict[str, float], reason: str
) -> None:
    agent, _ = _agent()
    good = _position()
    agent._on_position(good)
    last = agent.own
    agent._on_position(_position(**fields))  # type: ignore[arg-type]
    assert agent.own is last  # the last good state stays
    assert agent.drops == {("GLOBAL_POSITION_INT", reason): 1}
    assert agent._fix is good


def test_an_observation_is_published_in_the_mission_frame_with_its_accuracy() -> None:
    agent, bus = _agent()
    agent._on_camera(_camera())
    [(key, obs)] = bus.published
    assert key == keys.vehicle(MISSION, 1, "observation")
    assert isinstance(obs, Observation) and obs.observer == 1
    np.testing.assert_allclose(obs.p, HERE[:2], atol=0.02)
    assert obs.h_acc == pytest.approx(0.75)
    assert obs.v == pytest.approx((2.0, 1.0))  # (east, north)
    assert obs.vel_acc == pytest.approx(0.2) and obs.dist == pytest.approx(25.0)
    agent._on_camera(_camera(vel_acc=math.nan, dist=math.nan))
    (_, without) = bus.published[1]
    assert isinstance(without, Observation)
    assert without.v is None and without.vel_acc is None and without.dist is None
    assert without.seq > obs.seq
    assert agent.drops == {}


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        (dict(status=0), "not active"),  # CAMERA_TRACKING_STATUS_FLAGS_IDLE
        (dict(status=mavlink.CAMERA_TRACKING_STATUS_FLAGS_ERROR), "not active"),
        (dict(lat=0.0, lon=0.0), "no fix"),
        (dict(lat=ORIGIN.lat + 10.0), "too far"),
        (dict(h_acc=math.nan), "h_acc"),
        (dict(h_acc=0.0), "h_acc"),
    ],
)
def test_an_observation_that_is_not_active_or_not_valid_is_dropped_and_counted(
    fields: dict[str, float], reason: str
) -> None:
    agent, bus = _agent()
    agent._on_camera(_camera(**fields))  # type: ignore[arg-type]
    assert bus.published == []
    assert agent.drops == {("CAMERA_TRACKING_GEO_STATUS", reason): 1}


def _text(
    text: str, severity: int = mavlink.MAV_SEVERITY_CRITICAL, chunk: tuple[int, int] = (0, 0)
) -> Message:
    """STATUSTEXT `text` (at most 50 characters), chunk (id, seq) of a longer one."""
    return decoded(mavlink.MAVLink_statustext_message(severity, text.encode(), *chunk))


def test_autopilot_messages_are_relayed_whole_once() -> None:
    """A STATUSTEXT is relayed as a status event with its severity; PX4's long texts come
    in 50-character chunks of one id, relayed once whole; a repeat within TEXT_REPEAT s is
    kept for refusals' reasons but not relayed again."""
    agent, bus = _agent()
    long = "Arming denied: Resolve system health failures first"  # 51 characters
    agent._on_text(_text("PreArm: Need Position Estimate"))
    agent._on_text(_text(long[:50], chunk=(7, 0)))
    agent._on_text(_text(long[50:], chunk=(7, 1)))
    agent._on_text(_text("PreArm: Need Position Estimate"))
    details = [m.detail for _k, m in bus.published if m.TYPE == "status"]
    assert details == [
        "autopilot CRITICAL: PreArm: Need Position Estimate",
        f"autopilot CRITICAL: {long}",
    ]
    assert agent._said_since(0.0).endswith("PreArm: Need Position Estimate")
