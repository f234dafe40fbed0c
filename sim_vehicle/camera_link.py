"""A simulated tracking camera on real autopilots (SITL or a vehicle's camera port).

Real SITL autopilots carry no camera: this plays the emulator's world for them. Per vehicle
it opens one MAVLink connection to the autopilot's camera port, wired as a camera component
would be: system id = the vehicle's (scenario index i + 1), component MAV_COMP_ID_CAMERA,
its own 1 Hz HEARTBEAT (MAV_TYPE_CAMERA). On that link it asks the autopilot for
GLOBAL_POSITION_INT, runs the emulator's camera model (`sim_vehicle.world.World`) on the
positions the autopilots report, and sends CAMERA_TRACKING_GEO_STATUS for each target in
view; the autopilot routes it to the agent's link. Times are wall-clock seconds since the
cameras started; positions are the mission frame (ENU, m).
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicle.dynamics import Array
from sim_vehicle.sitl import AUTOPILOTS, instance_urls
from sim_vehicle.telemetry import camera_tracking_geo_status
from sim_vehicle.truth_log import TruthLog
from sim_vehicle.world import World
from vehicle_link.agent import mission_position
from vehicle_link.autopilot import Autopilot
from vehicle_link.clock import clock
from vehicle_link.laws.camera import CameraConfig
from vehicle_link.mavlink_io import LinkConfig, MavlinkLink, Message
from vehicle_link.mavlink_units import GlobalPosition
from vehicle_link.mission.schema import Scenario

log = logging.getLogger(__name__)

#: Steps per second of the camera clock: the camera frames and truth frames fall on them.
CLOCK_RATE = 50.0
#: Seconds between attempts to open a camera link that is refused (the autopilot starting).
RETRY_DELAY = 1.0
#: Seconds without a position after which the stream is asked for again (autopilot rebooted).
REASK_AFTER = 5.0


def sitl_camera_urls(autopilot: str, count: int, offset: int) -> tuple[str, ...]:
    """The camera connection strings of the `count` SITL instances `swarm sitl` runs from
    instance number `offset` on (`sim_vehicle.sitl.instance_urls`)."""
    return tuple(instance_urls(autopilot, offset + k)[1] for k in range(count))


@dataclass(frozen=True)
class CameraLinkConfig:
    """Cameras for vehicles first .. first + len(urls) - 1 of `scenario` (vehicle i: sysid
    i + 1, its camera's connection string urls[i - first]). position_rate:
    GLOBAL_POSITION_INT asked for (Hz); position_timeout: s after which a vehicle's last
    position is unknown (its camera sees nothing); connect_timeout: s a refused link is
    retried before the run fails; targets_wait: targets wait at their start until
    `start_targets`; truth_log: JSON Lines ground truth (`sim_vehicle.truth_log`)."""

    scenario: Scenario
    autopilot: str
    urls: tuple[str, ...]
    first: int = 0
    camera: CameraConfig = field(default_factory=CameraConfig)
    seed: int = 0
    position_rate: float = 20.0
    position_timeout: float = 1.0
    connect_timeout: float = 120.0
    truth_log: Path | None = None
    truth_rate: float = 10.0
    targets_wait: bool = False

    def __post_init__(self) -> None:
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot: one of {', '.join(AUTOPILOTS)}")
        if not (self.urls and self.first >= 0):
            raise ValueError("first/count: at least one vehicle, first >= 0")
        if self.first + self.count > self.scenario.n_vehicles:
            raise ValueError(
                f"first/count: vehicles {self.first}..{self.first + self.count - 1} are not "
                f"within the scenario's 0..{self.scenario.n_vehicles - 1}"
            )
        if not (self.position_rate > 0 and self.position_timeout > 0 and self.connect_timeout > 0):
            raise ValueError("position_rate, position_timeout, connect_timeout: must be > 0")

    @property
    def count(self) -> int:
        return len(self.urls)


class Cameras:
    """Every vehicle's camera. `run(stop)` until the stop event; `start_targets` releases
    waiting targets. drops counts the positions dropped, by (sysid, reason); sent the
    CAMERA_TRACKING_GEO_STATUS queued."""

    def __init__(self, config: CameraLinkConfig) -> None:
        self.config = config
        s = config.scenario
        self.world = World(s.targets, s.terrain_height, config.camera, config.seed, recording=False)
        self.sysids = [config.first + k + 1 for k in range(config.count)]
        self.links = [
            MavlinkLink(
                LinkConfig(
                    config.urls[k],
                    source_system=sysid,
                    source_component=mavlink.MAV_COMP_ID_CAMERA,
                    target_system=sysid,
                    heartbeat_type=mavlink.MAV_TYPE_CAMERA,
                )
            )
            for k, sysid in enumerate(self.sysids)
        ]
        self.p = np.full((config.count, 3), np.nan)  # last reported positions, ENU m
        self.p_time = np.full(config.count, -np.inf)  # when each arrived, s
        self.drops: Counter[tuple[int, str]] = Counter()
        self.sent = 0
        if config.targets_wait:
            self.world.targets_start = None
        self.truth = (
            None
            if config.truth_log is None
            else TruthLog(config.truth_log, config.truth_rate, 1.0, vehicles="reported")
        )
        self._t0: float | None = None

    def now(self) -> float:
        """Seconds since `run` started (0 before)."""
        return 0.0 if self._t0 is None else clock().monotonic() - self._t0

    def start_targets(self) -> None:
        """Start the waiting targets' scenario clock now (and log the "targets-start")."""
        if self.world.targets_start is None:
            t = self.now()
            self.world.targets_start = t
            log.info("targets start at t = %.2f s", t)
            if self.truth is not None:
                self.truth.event("targets-start", t)

    def positions(self, t: float) -> Array:
        """(N, 3) the vehicles' reported positions at time t, NaN rows where none arrived
        in the last position_timeout s."""
        fresh = t - self.p_time <= self.config.position_timeout
        return np.where(fresh[:, None], self.p, np.nan)

    def on_position(self, k: int, msg: Message) -> None:
        """GLOBAL_POSITION_INT of vehicle k; an implausible one is dropped and counted."""
        fix = GlobalPosition.from_message(msg)
        try:
            p = mission_position(
                fix.lat_deg, fix.lon_deg, fix.alt_amsl_m, self.config.scenario.origin
            )
        except ValueError as exc:
            self.drops[(self.sysids[k], str(exc))] += 1
            return
        if not np.isfinite(self.p_time[k]):
            log.info("camera %d: first position %s m", self.sysids[k], np.round(p, 2).tolist())
        self.p[k], self.p_time[k] = p, self.now()

    def dropped(self) -> Counter[tuple[int, str]]:
        """Input dropped, by (sysid, reason): implausible positions and malformed frames."""
        out = self.drops.copy()
        for sysid, link in zip(self.sysids, self.links, strict=True):
            if link.received["BAD_DATA"]:
                out[(sysid, "malformed frame")] = link.received["BAD_DATA"]
        return out

    def step(self, t: float) -> None:
        """The truth frame and the camera frames due at time t (s)."""
        p = self.positions(t)
        if self.truth is not None:
            self.truth.tick(t, p, self.world)
        for obs in self.world.observe(t, p):
            msg = camera_tracking_geo_status(
                obs, self.config.scenario.origin, self.config.camera.sigma_vel
            )
            self.links[obs.vehicle].send(msg)
            self.sent += 1

    async def run(self, stop: asyncio.Event) -> None:
        """Serve every camera until stop is set; ConnectionError if a link stays refused
        for connect_timeout s."""
        self._t0 = clock().monotonic()
        try:
            async with asyncio.TaskGroup() as tasks:
                work = [tasks.create_task(self._clock())]
                work += [tasks.create_task(self._serve(k)) for k in range(self.config.count)]
                await stop.wait()
                for task in work:
                    task.cancel()
        finally:
            for link in self.links:
                await link.close()
            if self.truth is not None:
                self.truth.close()

    async def _clock(self) -> None:
        """`step` at CLOCK_RATE Hz (the world and the truth log keep their own rates)."""
        while True:
            self.step(self.now())
            await clock().sleep(1.0 / CLOCK_RATE)

    async def _serve(self, k: int) -> None:
        """Vehicle k's link: open it (retried, bounded), then keep its position streaming."""
        link, url = self.links[k], self.config.urls[k]
        deadline = clock().monotonic() + self.config.connect_timeout
        while True:
            try:
                await link.open()
                break
            except OSError as exc:
                if clock().monotonic() >= deadline:
                    raise ConnectionError(
                        f"{url}: no connection in {self.config.connect_timeout:g} s "
                        f"({exc.strerror or exc})"
                    ) from None
                await clock().sleep(RETRY_DELAY)
        link.subscribe("GLOBAL_POSITION_INT", lambda msg: self.on_position(k, msg))
        log.info("camera %d: linked on %s", self.sysids[k], url)
        profile = Autopilot.named(self.config.autopilot)(link)
        while True:
            if await link.wait_autopilot(REASK_AFTER) is None:
                continue
            results = await profile.request_streams(
                {mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.config.position_rate}
            )
            log.info("camera %d: position stream %s", self.sysids[k], results)
            while await link.wait_message("GLOBAL_POSITION_INT", REASK_AFTER) is not None:
                pass
