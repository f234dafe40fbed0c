"""No setpoint on the wire ever leaves the safety envelope: a real agent flies the real
emulator over loopback with randomised formation commands, obstacles and neighbours chosen
to push every limit, and the test reads what the EMULATOR decoded from each
SET_POSITION_TARGET_* it received.

Checked per received setpoint, against the vehicle's true state at arrival (p, v):

* finite, and within the speed limits (|v_h| <= max_speed_h, |v_z| <= max_speed_v) and
  the feed-forward bound |a| <= max_accel, up to float32 rounding on the wire;
* the position rules as `vehicle_link.laws.envelope` defines them: the position predicted
  `horizon` s ahead, q = p + v·horizon, is no further outside the altitude band or the
  geofence than the vehicle already is (inside stays inside). The agent knows p only from
  its telemetry, so q carries the agent's position error: a tolerance of
  POS_SLACK + LAG·|v| metres;
* separation, where the envelope's later, harder stages cannot have overridden it (no
  speed clipping, q clearly inside the band and the fence): towards a neighbour clearly
  nearer than min_separation (the test's neighbours are at rest), no closing speed beyond
  half the vehicle's own (the pair's mean velocity, `closing_limit` being zero there). The
  agent knows its velocity from telemetry up to LAG s old: a tolerance of half the speed
  change the vehicle's acceleration limit allows in that time.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, note, settings
from hypothesis import strategies as st

from sim_vehicle import setpoints as sp
from tests.agent.support import emulated, ground_and_agent_buses
from vehicle_link.agent import Agent, AgentConfig
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand, VehicleState, bus_clock
from vehicle_link.control import ControlParams
from vehicle_link.failsafe import FailsafeParams
from vehicle_link.laws.avoidance import AvoidanceParams
from vehicle_link.laws.envelope import Envelope
from vehicle_link.mavlink_io import LinkConfig
from vehicle_link.mission.loader import load_scenario

MISSION = "envelope-wire"
SCENARIO = load_scenario("paper-1")
SEGMENT = 1.5  # s each formation command is flown
#: Position error of the agent's own estimate (telemetry age, loop jitter): m, and s × |v|.
POS_SLACK, LAG = 0.05, 0.1
#: Error (m/s) of the agent's own velocity: LAG s at the emulated vehicle's acceleration limit.
VEL_SLACK = LAG * SCENARIO.vehicle.max_accel_h
F32 = 1e-5  # relative rounding of MAVLink float32 fields


@dataclass(frozen=True)
class Segment:
    """One formation command, offsets relative to the vehicle's start (ENU m, m/s)."""

    centre: tuple[float, float, float]
    v_c: tuple[float, float, float]
    a_c: tuple[float, float, float]
    r_a: float
    k_s: float
    k_r: float
    saturation: float
    member: bool
    leader: int | None
    boxes: tuple[tuple[float, ...], ...]
    neighbours: tuple[tuple[float, float, float], ...]  # offsets from the vehicle


@dataclass(frozen=True)
class Flight:
    flavour: str
    envelope: Envelope  # fence relative to the vehicle's start
    segments: tuple[Segment, ...]


def _f(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _v3(bound: float, z: tuple[float, float] | None = None) -> st.SearchStrategy[tuple]:
    lo, hi = z or (-bound, bound)
    return st.tuples(_f(-bound, bound), _f(-bound, bound), _f(lo, hi))


def _offset(direction: tuple[float, float, float], r: float) -> tuple[float, float, float]:
    """The offset of length r (m) along direction (east when it is zero)."""
    u = np.asarray(direction)
    norm = float(np.linalg.norm(u))
    x, y, z = r * (u / norm if norm > 0 else np.array([1.0, 0.0, 0.0]))
    return float(x), float(y), float(z)


@st.composite
def segments(draw: st.DrawFn, env: Envelope, gentle: bool | None = None) -> Segment:
    """A command far outside the envelope (speeds, altitude, fence), or a gentle one that
    leaves the separation stage the last word (no repulsion, which would keep the
    neighbours clear by itself); neighbours within min_separation."""
    box = st.tuples(_f(-8, 8), _f(-8, 8), _f(0, 6), _f(0.5, 3), _f(0.5, 3), _f(1, 4))
    sep = env.min_separation
    near = st.builds(_offset, _v3(1.0), st.floats(0.3, 0.9).map(lambda k: k * sep))
    if (
        draw(st.booleans()) if gentle is None else gentle
    ):  # gentle: slow, inside the band, the formation law unsaturated
        middle = (env.altitude_floor + env.altitude_ceiling) / 2
        centre, v_c, a_c = draw(_v3(1.0, (middle, middle))), draw(_v3(0.4)), (0.0, 0.0, 0.0)
        gains = (draw(_f(0.5, 2.0)), draw(_f(0.05, 0.3)), 0.0, draw(_f(0.2, 0.3)))
        member, leader, boxes = True, None, ()
    else:
        centre, v_c, a_c = draw(_v3(25.0, (-6.0, 20.0))), draw(_v3(8.0)), draw(_v3(4.0))
        gains = (draw(_f(0.5, 5.0)), draw(_f(0.1, 4.0)), draw(_f(0.0, 10.0)), draw(_f(0.5, 10.0)))
        member, leader = draw(st.booleans()), draw(st.sampled_from([None, None, 1, 2]))
        boxes = tuple(draw(st.lists(box, max_size=2)))
    return Segment(
        centre=centre,
        v_c=v_c,
        a_c=a_c,
        r_a=gains[0],
        k_s=gains[1],
        k_r=gains[2],
        saturation=gains[3],
        member=member,
        leader=leader,
        boxes=boxes,
        neighbours=tuple(draw(st.lists(near, min_size=2 if gentle else 0, max_size=3))),
    )


def _rectangle(a: float, b: float) -> np.ndarray:
    """Vertices (4, 2) of the rectangle |x| <= a, |y| <= b (m)."""
    return np.array([[-a, -b], [a, -b], [a, b], [-a, b]])


@st.composite
def flights(draw: st.DrawFn) -> Flight:
    floor = draw(_f(1.0, 2.0))
    half = draw(st.tuples(_f(3.0, 8.0), _f(3.0, 8.0)))
    polygon = draw(st.booleans())
    envelope = Envelope(
        max_speed_h=draw(_f(1.0, 3.0)),
        max_speed_v=draw(_f(0.8, 2.0)),
        altitude_floor=floor,
        altitude_ceiling=floor + draw(_f(1.5, 4.0)),
        min_separation=draw(_f(1.5, 3.0)),
        horizon=draw(_f(0.5, 2.0)),
        max_accel=draw(_f(0.5, 3.0)),
        fence_radius=None if polygon else min(half),
        fence_polygon=_rectangle(*half) if polygon else None,
    )
    return Flight(
        flavour=draw(st.sampled_from(["ardupilot", "px4"])),
        envelope=envelope,
        segments=(
            *draw(st.lists(segments(envelope), min_size=2, max_size=3)),
            draw(segments(envelope, gentle=True)),  # so that every flight tests separation
        ),
    )


def _shifted(env: Envelope, xy: np.ndarray) -> Envelope:
    """The envelope with its geofence moved by xy (m): centred on the vehicle's start."""
    polygon = None if env.fence_polygon is None else env.fence_polygon + xy
    centre = (float(xy[0]), float(xy[1]))
    return Envelope(
        env.max_speed_h, env.max_speed_v, env.altitude_floor, env.altitude_ceiling,
        env.min_separation, env.horizon, env.max_accel, env.fence_radius, centre, polygon,
    )  # fmt: skip


def _fence_gauge(env: Envelope, xy: np.ndarray) -> float:
    """A convex gauge of the geofence at xy (m): > 0 outside (at most the distance out),
    <= 0 inside, its depth inside for the disc and the rectangles drawn here."""
    if env.fence_radius is not None:
        return float(np.hypot(*(xy - env.fence_centre))) - env.fence_radius
    assert env._edges is not None
    normals, offsets = env._edges
    return float(np.max(normals @ xy - offsets))


def _band_excess(env: Envelope, z: float) -> float:
    return max(env.altitude_floor - z, z - env.altitude_ceiling, 0.0)


@dataclass(frozen=True)
class Received:
    """One setpoint as the emulator decoded it, with the vehicle's true state at arrival and
    the neighbour positions the agent was being sent then (None right after a change)."""

    setpoint: sp.Setpoint | sp.Rejected
    p: np.ndarray
    v: np.ndarray
    neighbours: tuple[np.ndarray, ...] | None


def _check(env: Envelope, got: Received) -> list[str]:
    """The envelope violations of one received setpoint (empty when it is inside)."""
    s = got.setpoint
    if isinstance(s, sp.Rejected) or s.velocity is None or s.position is not None:
        return [f"not a velocity setpoint: {s}"]
    v, a = s.velocity, s.acceleration
    if not (np.all(np.isfinite(v)) and (a is None or np.all(np.isfinite(a)))):
        return [f"non-finite setpoint {v}, {a}"]
    bad = []
    speed_h = float(np.hypot(v[0], v[1]))
    if speed_h > env.max_speed_h * (1 + F32):
        bad.append(f"horizontal speed {speed_h} > {env.max_speed_h}")
    if abs(v[2]) > env.max_speed_v * (1 + F32):
        bad.append(f"vertical speed {v[2]} beyond ±{env.max_speed_v}")
    if a is not None and float(np.linalg.norm(a)) > env.max_accel * (1 + F32):
        bad.append(f"feed-forward |a| {np.linalg.norm(a)} > {env.max_accel}")
    slack = POS_SLACK + LAG * float(np.linalg.norm(got.v))
    q = got.p + v * env.horizon
    if _band_excess(env, q[2]) > _band_excess(env, got.p[2]) + slack:
        bad.append(f"predicted altitude {q[2]:.2f} leaves the band from {got.p[2]:.2f}")
    if max(_fence_gauge(env, q[:2]), 0.0) > max(_fence_gauge(env, got.p[:2]), 0.0) + slack:
        bad.append(f"predicted position {q[:2]} leaves the geofence from {got.p[:2]}")
    enforced = (
        speed_h < env.max_speed_h * (1 - 1e-3)
        and abs(v[2]) < env.max_speed_v * (1 - 1e-3)
        and env.altitude_floor + slack < q[2] < env.altitude_ceiling - slack
        and _fence_gauge(env, q[:2]) < -slack
    )
    for m in got.neighbours or () if enforced else ():
        d = m - got.p
        r = float(np.linalg.norm(d))
        if slack < r < env.min_separation - slack:
            closing = float(v @ d) / r
            allowed = 0.5 * max(float(got.v @ d) / r + VEL_SLACK, 0.0)
            if closing > 1e-3 + allowed + float(np.linalg.norm(v)) * 2 * slack / r:
                bad.append(
                    f"closing at {closing:.3f} m/s (allowed {allowed:.3f}) on a neighbour "
                    f"{r:.2f} m away"
                )
    return bad


async def _fly(flight: Flight) -> tuple[Envelope, list[Received]]:
    received: list[Received] = []
    stop = asyncio.Event()
    async with emulated(flight.flavour, 1, SCENARIO) as (emulator, urls):
        vehicle, fleet = emulator.vehicles[0], emulator.fleet
        start = fleet.p[vehicle.i].copy()
        env = _shifted(flight.envelope, start[:2])
        sent: dict[str, tuple[np.ndarray, ...] | None] = {"neighbours": ()}

        def record(_t: float, setpoint: sp.Setpoint | sp.Rejected) -> None:
            i = vehicle.i
            p, v = fleet.p[i].copy(), fleet.v[i].copy()
            received.append(Received(setpoint, p, v, sent["neighbours"]))

        vehicle.on_setpoint = record
        config = AgentConfig(
            vehicle_id=1,
            mission=MISSION,
            link=LinkConfig(urls[0]),
            origin=SCENARIO.origin,
            control=ControlParams(envelope=env, avoidance=AvoidanceParams()),
            failsafe=FailsafeParams(t_cmd=1.0, t_lost=30.0),
        )
        states: asyncio.Queue[VehicleState] = asyncio.Queue()
        async with (
            ground_and_agent_buses() as (gcs, agent_bus),
            asyncio.TaskGroup() as tasks,
        ):
            gcs.subscribe(
                keys.vehicle(MISSION, 1, "state"), VehicleState, lambda _k, s: states.put_nowait(s)
            )
            tasks.create_task(Agent(config, agent_bus).run(stop))
            seq = 0

            def publish(segment: Segment, neighbours: tuple[np.ndarray, ...]) -> None:
                nonlocal seq
                seq += 1
                t = bus_clock()
                gcs.publish(keys.formation_command(MISSION), FormationCommand(
                    t=t, seq=seq, centre=tuple(start + segment.centre), v_c=segment.v_c,
                    a_c=segment.a_c, members=(1, 2) if segment.member else (2,),
                    r_a=segment.r_a, k_s=segment.k_s, k_r=segment.k_r,
                    saturation=segment.saturation, leader=segment.leader,
                    obstacles=tuple((*(start + b[:3]), *b[3:]) for b in segment.boxes),
                ))  # fmt: skip
                for k, p in enumerate(neighbours):
                    gcs.publish(keys.vehicle(MISSION, k + 2, "state"), VehicleState(
                        id=k + 2, t=t, seq=seq, p=tuple(p), v=(0.0, 0.0, 0.0),
                        autopilot="ardupilot", mode="GUIDED", armed=True, status="flying",
                    ))  # fmt: skip

            try:
                async with asyncio.timeout(40):  # take off on the first command
                    while (await states.get()).status != "flying":
                        publish(flight.segments[0], ())
                    while fleet.p[vehicle.i, 2] < env.altitude_floor - 0.25:  # and climb
                        publish(flight.segments[0], ())
                        await asyncio.sleep(0.1)  # the ground station's command rate
                loop = asyncio.get_running_loop()
                for segment in flight.segments:
                    here = fleet.p[vehicle.i].copy()
                    neighbours = tuple(here + np.asarray(o) for o in segment.neighbours)
                    sent["neighbours"] = None  # the agent may still use the previous ones
                    changed = loop.time()
                    while (now := loop.time()) < changed + SEGMENT:
                        if now > changed + 0.3:
                            sent["neighbours"] = neighbours
                        publish(segment, neighbours)
                        await asyncio.sleep(0.1)  # the ground station's command rate
            finally:
                stop.set()
    return env, received


@settings(  # each example is a flight of about 10 s: a few of them, reported unshrunk
    max_examples=3,
    deadline=None,
    phases=(Phase.explicit, Phase.generate),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(flights())
@pytest.mark.timeout(150)
def test_no_setpoint_on_the_wire_leaves_the_envelope(flight: Flight) -> None:
    env, received = asyncio.run(_fly(flight))
    note(f"{len(received)} setpoints received")
    assert len(received) > 20
    violations = [(k, why) for k, got in enumerate(received) for why in _check(env, got)]
    assert not violations, violations[:10]
