"""MAVLink integer fields <-> SI (`vehicle_link.mavlink_units`): the emulator's encoders and
the agent's decoders agree, truncation and rounding where each is used."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_link import mavlink_units as mu


def test_a_global_position_decodes_to_si_and_mission_axes() -> None:
    msg = mavlink.MAVLink_global_position_int_message(
        0,
        mu.degrees_e7(47.3977420),
        mu.degrees_e7(-8.5455940),
        mu.millimetres(488.25),
        mu.millimetres(-1.5),
        mu.centimetres_per_s(1.25),
        mu.centimetres_per_s(-2.5),
        mu.centimetres_per_s(0.5),
        mu.centidegrees(math.radians(-90.0)),
    )
    fix = mu.GlobalPosition.from_message(msg)
    assert fix.lat_deg == pytest.approx(47.3977420, abs=1e-7)
    assert fix.lon_deg == pytest.approx(-8.5455940, abs=1e-7)
    assert (fix.alt_amsl_m, fix.relative_alt_m) == pytest.approx((488.25, -1.5))
    assert fix.velocity_enu == pytest.approx((-2.5, 1.25, -0.5))  # east, north, up
    assert fix.heading_rad == pytest.approx(math.radians(270.0))
    unknown = mavlink.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, mu.UINT16_MAX)
    assert math.isnan(mu.GlobalPosition.from_message(unknown).heading_rad)


def test_encoders_truncate_towards_zero_but_rounded_rounds() -> None:
    assert mu.degrees_e7(-1.23456789) == -12345678
    assert mu.degrees_e7_rounded(-1.23456789) == -12345679
    assert (mu.millimetres(-0.0019), mu.centimetres_per_s(0.019)) == (-1, 1)
    assert (mu.millivolts(12.6), mu.centiamps(-0.019), mu.percent(0.999)) == (12600, -1, 99)
    assert mu.centidegrees(-1e-3) == 35994 and mu.compass_degrees(math.pi) == 180.0


def test_heartbeat_bits_and_hdop() -> None:
    def beat(base_mode: int) -> mavlink.MAVLink_heartbeat_message:
        return mavlink.MAVLink_heartbeat_message(2, 3, base_mode, 0, 4, 3)

    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert mu.is_armed(beat(armed | custom)) and not mu.is_armed(beat(custom))
    assert mu.has_custom_modes(beat(custom)) and not mu.has_custom_modes(beat(armed))
    assert (mu.hdop(80), mu.hdop(mu.UINT16_MAX)) == (0.8, None)
    assert mu.no_fix(0.0, 0.0) and not mu.no_fix(0.0, 1e-7)
