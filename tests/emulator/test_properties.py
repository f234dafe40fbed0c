"""Property tests: any well-framed message with any field values is handled without an
exception escaping, and the fleet state stays finite."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.emulator.harness import Bench

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([0.0, 1.0, -1.0, 4.0, 6.0, 21196.0, 1e9, math.nan]),
)
commands = st.sampled_from([20, 21, 22, 176, 178, 400, 410, 510, 511, 512, 520, 31000])
masks = st.one_of(st.integers(0, 0xFFFF), st.sampled_from([3527, 3576, 3072, 0b110000111111]))
frames = st.one_of(st.integers(0, 255), st.sampled_from([1, 7, 8, 9]))
params = st.sampled_from(
    [b"GUID_TIMEOUT", b"WPNAV_SPEED", b"LAND_SPEED", b"SR0_POSITION", b"NOPE", b"MPC_XY_VEL_MAX"]
)


def _message(b: Bench, data: st.DataObject) -> object:
    g = b.gcs
    kind = data.draw(st.sampled_from(["cmd", "cmd_int", "local", "global", "param", "mode"]))
    f = [data.draw(floats) for _ in range(16)]
    if kind == "cmd":
        return g.command_long_encode(1, 1, data.draw(commands), 0, *f[:7])
    if kind == "cmd_int":
        x, y = (data.draw(st.integers(-(2**31), 2**31 - 1)) for _ in range(2))
        return g.command_int_encode(
            1, 1, data.draw(frames), data.draw(commands), 0, 0, *f[:4], x, y, f[4]
        )
    if kind == "local":
        return g.set_position_target_local_ned_encode(
            0, 1, 1, data.draw(frames), data.draw(masks), *f[:11]
        )
    if kind == "global":
        lat, lon = (data.draw(st.integers(-(2**31), 2**31 - 1)) for _ in range(2))
        return g.set_position_target_global_int_encode(
            0, 1, 1, data.draw(frames), data.draw(masks), lat, lon, *f[:9]
        )
    if kind == "param":
        return g.param_set_encode(1, 1, data.draw(params), f[0], data.draw(st.integers(1, 10)))
    return g.set_mode_encode(
        1, data.draw(st.integers(0, 255)), data.draw(st.integers(0, 2**32 - 1))
    )


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), flavour=st.sampled_from(["ardupilot", "px4"]))
def test_arbitrary_field_values_never_break_the_vehicle(data: st.DataObject, flavour: str) -> None:
    b = Bench(flavour, count=1, ready=0.0)
    b.airborne(0) if flavour == "ardupilot" else b.command(0, 400, 1)
    for _ in range(data.draw(st.integers(1, 12))):
        b.send(0, _message(b, data))  # type: ignore[arg-type]
        b.run(0.2)
    b.run(1.0)
    assert np.isfinite(b.fleet.p).all() and np.isfinite(b.fleet.v).all()
    assert b.fleet.p[0, 2] >= b.fleet.ground
    assert b.command(0, 31999) == 3  # still answering


@settings(max_examples=200, deadline=None)
@given(
    kind=st.sampled_from(["local", "global", "cmd", "hb", "param"]),
    values=st.lists(st.floats(allow_nan=False, width=32), min_size=16, max_size=16),
    ints=st.lists(st.integers(0, 255), min_size=4, max_size=4),
    cut=st.integers(0, 80),
)
def test_fast_decoder_matches_pymavlink(
    kind: str, values: list[float], ints: list[int], cut: int
) -> None:
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    from sim_vehicle.codec import Counters, Parser

    g = dialect.MAVLink(None, ints[0], ints[1])
    msgs = {
        "local": lambda: g.set_position_target_local_ned_encode(
            0, *ints[2:], 1, 3527, *values[:11]
        ),
        "global": lambda: g.set_position_target_global_int_encode(
            0, ints[2], ints[3], 5, 0, 1, 2, *values[:9]
        ),
        "cmd": lambda: g.command_long_encode(ints[2], ints[3], 400, 0, *values[:7]),
        "hb": lambda: g.heartbeat_encode(6, 8, ints[2], ints[3], 4),
        "param": lambda: g.param_set_encode(1, 1, b"GUID_TIMEOUT", values[0], 9),  # has arrays
    }
    stream = b"".join(msgs[kind]().pack(g) for _ in range(3))
    chunks = [stream[:cut], stream[cut:]]  # split anywhere: buffering across reads
    mine = Parser(Counters())
    got = [m for chunk in chunks for m in mine.parse(chunk)]
    ref = dialect.MAVLink(None)
    want = ref.parse_buffer(stream) or []
    assert [m.to_dict() for m in got] == [m.to_dict() for m in want]
    assert [(m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) for m in got] == [
        (m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) for m in want
    ]


def test_lean_packer_matches_pymavlink_for_every_telemetry_message() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    from sim_vehicle.codec import Encoder
    from sim_vehicle.telemetry import BUILDERS

    for flavour in ("ardupilot", "px4"):
        b = Bench(flavour, count=1, ready=0.0)
        b.run(0.1)
        b.command(0, 400, 1)
        v = b.em.vehicles[0]
        enc = Encoder(7)
        ref = dialect.MAVLink(None, 7, 1)
        for msg_id, build in BUILDERS.items():
            msg = build(v, b.fleet.t)
            if msg is None:
                continue
            ref.seq = enc._mav.seq
            assert enc.pack(msg) == msg.pack(ref), msg_id
