"""`swarm response --mission M --mavlink CONN`: fly one vehicle through the manoeuvres a
vehicle profile is fitted to and print what its own reports show (`vehicle_link.response`).

The flight, on the agent's own link and autopilot classes: arm, the autopilot's own
take-off to --altitude m, its setpoint mode on zero-velocity setpoints for --hover s, a
horizontal velocity step of --speed m/s for --step-time s towards the geofence's centre
(--heading to choose), then no setpoint at all until the vehicle has stopped by itself
(the autopilot's setpoint timeout and its action), then the autopilot's own landing until
it disarms. Every setpoint passes the mission's safety envelope; a step the envelope had
to change is not the step asked for, and the command says so and fails.

A manoeuvre that fails, or Ctrl-C, lands the vehicle (the autopilot's own landing) before
the command ends. The vehicle moves: give it room (about 25 m along the step on
ArduCopter, whose GUID_TIMEOUT keeps the last velocity for 3 s). Exit status: 0 measured,
1 a manoeuvre failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vehicle_link import response
from vehicle_link.autopilot import Autopilot, result_name
from vehicle_link.clock import clock
from vehicle_link.errors import OptionError
from vehicle_link.frames import geodetic_to_enu
from vehicle_link.laws.checks import require_finite, require_positive
from vehicle_link.laws.envelope import Clip, apply_envelope_row
from vehicle_link.mavlink_io import MAV_RESULT_ACCEPTED, LinkConfig, MavlinkLink, Message
from vehicle_link.mavlink_units import GlobalPosition, no_fix
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import Scenario

#: Hz of the position reports asked for, and of the setpoints sent.
RATE = 20.0
#: s allowed for each phase: arming (a cold ArduCopter takes 20-40 s), take-off, the stop,
#: the landing.
ARM_TIMEOUT, TAKEOFF_TIMEOUT, STOP_TIMEOUT, LAND_TIMEOUT = 90.0, 40.0, 20.0, 60.0
#: s on zero-velocity setpoints before the setpoint mode is asked for (PX4 needs them first).
PRESTREAM = 1.0


class ManoeuvreError(RuntimeError):
    """A manoeuvre that did not happen; str() says which and why."""


@dataclass
class Track:
    """The vehicle's reports as they arrive: time (monotonic s), mission-frame ENU position
    (m), ENU velocity (m/s)."""

    scenario: Scenario
    t: list[float] = field(default_factory=list)
    p: list[tuple[float, float, float]] = field(default_factory=list)
    v: list[tuple[float, float, float]] = field(default_factory=list)

    def add(self, msg: Message) -> None:
        fix = GlobalPosition.from_message(msg)
        if no_fix(fix.lat_deg, fix.lon_deg):
            return  # no position yet
        enu = geodetic_to_enu(fix.lat_deg, fix.lon_deg, fix.alt_amsl_m, self.scenario.origin)
        self.t.append(clock().monotonic())
        self.p.append(tuple(float(x) for x in enu))  # type: ignore[arg-type]
        self.v.append(fix.velocity_enu)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """t, p, v and the heights above the ground (`response.heights`)."""
        p = np.array(self.p).reshape(-1, 3)
        return np.array(self.t), p, np.array(self.v).reshape(-1, 3), response.heights(p)

    def height(self) -> float:
        return self.p[-1][2] - self.p[0][2] if self.p else 0.0


@dataclass(frozen=True)
class Plan:
    """The manoeuvres: altitude (m above home), hover and step times (s), the step's speed
    (m/s) and heading (deg from north; None: towards the geofence's centre)."""

    altitude: float = 5.0
    hover: float = 8.0
    speed: float = 3.0
    step_time: float = 3.0
    heading: float | None = None

    def __post_init__(self) -> None:
        require_positive(self, "altitude", "hover", "speed", "step_time")
        if self.heading is not None:
            require_finite(self, "heading")


class Flight:
    """One response flight of the autopilot on `link`."""

    def __init__(self, link: MavlinkLink, autopilot: Autopilot, scenario: Scenario, plan: Plan):
        self.link, self.autopilot, self.plan = link, autopilot, plan
        self.envelope = scenario.envelope
        self.track = Track(scenario)
        self.velocity: np.ndarray | None = None  # ENU m/s streamed; None: no setpoints
        self.clipped = 0
        self.events: dict[str, float] = {}  # phase -> monotonic s it began
        link.subscribe("GLOBAL_POSITION_INT", self.track.add)

    def now(self) -> float:
        return clock().monotonic()

    async def stream(self) -> None:
        """Send `self.velocity` through the envelope at RATE Hz while it is set."""
        tick = clock().monotonic()
        while True:
            tick += 1.0 / RATE
            await clock().sleep(max(tick - clock().monotonic(), 0.0))
            if self.velocity is None or not self.track.p:
                continue
            p = np.array([self.track.p[-1]])
            u = np.array([self.track.v[-1]])
            result = apply_envelope_row(p, 0, self.velocity, self.envelope, u)
            if result.clipped[0, Clip.GEOFENCE : Clip.SPEED_V + 1].any():
                self.clipped += 1
            self.autopilot.send_velocity(result.v[0], None)

    async def until(self, what: str, timeout: float, done: object) -> float:
        """Wait for each position report until `done()` holds; its time, or ManoeuvreError."""
        deadline = self.now() + timeout
        while self.now() < deadline:
            await self.link.wait_message("GLOBAL_POSITION_INT", 1.0)
            if done():  # type: ignore[operator]
                return self.now()
        raise ManoeuvreError(f"{what}: not within {timeout:g} s")

    def _accepted(self, what: str, result: int) -> None:
        if result != MAV_RESULT_ACCEPTED:
            raise ManoeuvreError(f"{what}: {result_name(result)}{self._reason()}")

    def _reason(self) -> str:
        text = self.link.last.get("STATUSTEXT")
        return f" ({text.text})" if text is not None else ""

    def step_vector(self) -> np.ndarray:
        """The step (ENU m/s): --heading, or towards the geofence's centre."""
        if self.plan.heading is not None:
            h = math.radians(self.plan.heading)
            direction = np.array([math.sin(h), math.cos(h)])
        else:
            centre = np.array(self.envelope.fence_centre, dtype=float)
            direction = centre - np.array(self.track.p[-1][:2])
            norm = float(np.linalg.norm(direction))
            direction = direction / norm if norm > 1.0 else np.array([1.0, 0.0])
        return np.array([*(self.plan.speed * direction), 0.0])

    def stopped_since(self, since: float) -> bool:
        """Still (`response.still_from`) at some time from `since` on."""
        t, p, _, _ = self.track.arrays()
        return response.still_from(t, p, since) is not None

    def save(self, path: Path) -> None:
        t, p, v, h = self.track.arrays()
        t0 = self.events.get("takeoff", t[0] if t.size else 0.0)
        phases = {f"t_{k}": v - t0 for k, v in self.events.items()}
        np.savez(path, t=t - t0, p=p, v=v, h=h, **phases)  # type: ignore[arg-type]

    async def land_after_failure(self) -> None:
        """A flight that failed (or was interrupted) while armed: the autopilot's own landing,
        waited for up to LAND_TIMEOUT s; said on stderr."""
        self.velocity = None
        if not self.autopilot.armed():
            return
        result = await self.autopilot.land()
        print(f"swarm response: landing the vehicle: {result_name(result)}", file=sys.stderr)
        if result == MAV_RESULT_ACCEPTED:
            with contextlib.suppress(ManoeuvreError):
                await self.until("land", LAND_TIMEOUT, lambda: not self.autopilot.armed())

    async def fly(self) -> response.Response:
        plan, autopilot = self.plan, self.autopilot
        self._accepted("arm", await autopilot.arm_when_ready(ARM_TIMEOUT))
        t_takeoff = self.events["takeoff"] = self.now()
        self._accepted("take-off", await autopilot.takeoff(plan.altitude))
        height = response.REACHED * plan.altitude
        await self.until("take-off", TAKEOFF_TIMEOUT, lambda: self.track.height() >= height)
        t_up = self.now()
        await self.until("settle after take-off", TAKEOFF_TIMEOUT, lambda: self.stopped_since(t_up))

        self.velocity = np.zeros(3)
        await clock().sleep(PRESTREAM)
        self._accepted("setpoint mode", await autopilot.enter_offboard())
        t_hover = self.events["hover"] = self.now()
        await clock().sleep(plan.hover)
        t_step = self.events["step"] = self.now()
        step = self.step_vector()
        self.velocity = step
        await clock().sleep(plan.step_time)
        self.velocity = None
        t_last = self.events["last_setpoint"] = self.now()
        if self.clipped:
            raise ManoeuvreError(
                f"hover and step: the envelope changed {self.clipped} setpoints (geofence, "
                "altitude or speed limits): give the vehicle room, lower --speed or change "
                "--altitude"
            )
        await self.until("stop", STOP_TIMEOUT, lambda: self.stopped_since(t_last))
        heartbeat = self.link.heartbeat
        stop_mode = autopilot.mode_name(heartbeat) if heartbeat is not None else "?"

        t_land = self.events["land"] = self.now()
        self._accepted("land", await autopilot.land())
        await self.until("land", LAND_TIMEOUT, lambda: not autopilot.armed())
        t_disarmed = self.now()

        t, p, v, h = self.track.arrays()
        t10, t90 = response.rise_times(t, v, t_step, step)
        stop_s, stop_distance = response.stop(t, p, t_last)
        landing = t >= t_land
        return response.Response(
            takeoff_s=response.takeoff_time(t, h, t_takeoff, plan.altitude),
            climb_rate=response.mean_rate(t, h, 0.2 * plan.altitude, 0.8 * plan.altitude),
            hover_drift=response.hover_drift(t, p, t_hover, t_step),
            step_t10=t10,
            step_t90=t90,
            stop_s=stop_s,
            stop_distance=stop_distance,
            stop_mode=stop_mode,
            descent_rate=response.mean_rate(
                t[landing], h[landing], 0.8 * plan.altitude, 0.2 * plan.altitude
            ),
            land_s=t_disarmed - t_land,
        )


async def measure(
    url: str, scenario: Scenario, plan: Plan, timeout: float, track: Path | None = None
) -> response.Response:
    """Fly the response flight on the autopilot at `url`; with `track`, the reports it
    read and the phases' start times saved there (.npz, s since the take-off command)."""
    async with MavlinkLink(LinkConfig(url)) as link:
        heartbeat = await link.wait_autopilot(timeout)
        if heartbeat is None:
            raise ManoeuvreError(f"{url}: no autopilot heartbeat within {timeout:g} s")
        autopilot = Autopilot.for_heartbeat(heartbeat)(link)
        await autopilot.request_streams({33: RATE, 245: 2.0})  # GLOBAL_POSITION_INT, EXT_SYS
        flight = Flight(link, autopilot, scenario, plan)
        async with asyncio.TaskGroup() as tasks:
            streamer = tasks.create_task(flight.stream())
            try:
                return await flight.fly()
            except (ManoeuvreError, asyncio.CancelledError):
                streamer.cancel()
                await asyncio.shield(flight.land_after_failure())
                raise
            finally:
                streamer.cancel()
                if track is not None:
                    flight.save(track)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", required=True, help="mission (its origin and safety envelope)")
    p.add_argument("--mavlink", required=True, metavar="CONN", help="the vehicle's connection")
    p.add_argument("--altitude", type=float, default=5.0, help="take-off height, m (default 5)")
    p.add_argument("--hover", type=float, default=8.0, help="s told to stay (default 8)")
    p.add_argument("--speed", type=float, default=3.0, help="the step's m/s (default 3)")
    p.add_argument("--step-time", type=float, default=3.0, help="the step's s (default 3)")
    p.add_argument("--heading", type=float, help="the step's deg from north (default: inwards)")
    p.add_argument("--timeout", type=float, default=30.0, help="s to wait for the heartbeat")
    p.add_argument("--json", action="store_true", help="print the numbers as JSON")
    p.add_argument("--track", type=Path, help="save the reports read (.npz) for a fit")


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.mission)
    try:
        plan = Plan(args.altitude, args.hover, args.speed, args.step_time, args.heading)
        LinkConfig(args.mavlink)
    except ValueError as exc:
        key, _, reason = str(exc).partition(":")
        raise OptionError(f"--{key.replace('_', '-')}:{reason}") from None
    if not args.timeout > 0:
        raise OptionError(f"--timeout: must be > 0 s, got {args.timeout}")
    if not scenario.envelope.altitude_floor < plan.altitude < scenario.envelope.altitude_ceiling:
        raise OptionError(
            f"--altitude: {plan.altitude:g} m is outside {scenario.name}'s altitude band "
            f"({scenario.envelope.altitude_floor:g}..{scenario.envelope.altitude_ceiling:g} m)"
        )
    failed: list[BaseException] = []
    try:
        with contextlib.redirect_stdout(sys.stderr):  # pymavlink's TCP retries
            measured = asyncio.run(measure(args.mavlink, scenario, plan, args.timeout, args.track))
    except* ManoeuvreError as group:
        failed.extend(group.exceptions)
    if failed:
        print(f"swarm response: error: {failed[0]}", file=sys.stderr)
        return 1
    numbers = measured.as_dict()
    if args.json:
        print(json.dumps(numbers, indent=2))
    else:
        for key, value in numbers.items():
            print(f"{key:>14}  {value}")
    return 0
