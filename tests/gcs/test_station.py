"""The ground station over real Zenoh peers: test publishers play four agents (presence,
states, camera observations of a moving target); the station fuses the observations and
publishes formation commands whose members follow presence and state age. It starts the
formation only once every vehicle is at its start position (or at the staging timeout).
When the observations stop, the centre flies the search pattern; when they come back, the
orbit resumes."""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Callable

import numpy as np
import pytest

from estimator import TrackerConfig
from gcs.station import GroundStation, StationConfig
from tests.netutil import zenoh_endpoint
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    FormationCommand,
    Observation,
    TargetEstimate,
    VehicleState,
    bus_clock,
)
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.laws.guidance import centre_velocity
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import TargetLostConfig

pytestmark = pytest.mark.timeout(60)
SCENARIO = load_scenario("paper-2")
MISSION = SCENARIO.name
T0 = bus_clock()
TARGET_P, TARGET_V = np.array([5.0, 5.0]), np.array([2.0, -2.0])


def truth(t: float) -> np.ndarray:
    return TARGET_P + TARGET_V * (t - T0)


async def _agent(
    bus: Bus,
    vid: int,
    observes: bool | asyncio.Event,
    running: asyncio.Event,
    target: Callable[[float], np.ndarray] = truth,
) -> None:
    """A fake agent: flying state at 10 Hz and, for observers (while `observes` is set),
    noisy observations of the target at `target(t)`."""
    rng = np.random.default_rng(vid)
    seq = 0
    while running.is_set():
        seq += 1
        t = bus_clock()
        bus.publish(
            keys.vehicle(MISSION, vid, "state"),
            VehicleState(
                id=vid,
                t=t,
                seq=seq,
                p=(float(vid), 0.0, 10.0),
                v=(0.0, 0.0, 0.0),
                autopilot="px4",
                mode="OFFBOARD",
                armed=True,
                status="flying",
            ),
        )
        if observes is True or (isinstance(observes, asyncio.Event) and observes.is_set()):
            p = target(t) + rng.normal(0.0, 0.5, 2)
            bus.publish(
                keys.vehicle(MISSION, vid, "observation"),
                Observation(observer=vid, t=t, seq=seq, p=(float(p[0]), float(p[1])), h_acc=0.5),
            )
        await asyncio.sleep(0.1)  # the publication rate


async def _station() -> None:
    endpoint = zenoh_endpoint()
    config = StationConfig(scenario=SCENARIO, member_max_age=0.5)
    commands: asyncio.Queue[FormationCommand] = asyncio.Queue()
    estimates: list[TargetEstimate] = []
    stop, fleet_on, straggler_on = asyncio.Event(), asyncio.Event(), asyncio.Event()
    fleet_on.set()
    straggler_on.set()
    async with (
        Bus(BusConfig(listen=(endpoint,))) as gcs_bus,
        Bus(BusConfig(connect=(endpoint,))) as fleet,
        Bus(BusConfig(connect=(endpoint,))) as straggler,
        asyncio.TaskGroup() as tasks,
    ):
        fleet.subscribe(
            keys.formation_command(MISSION), FormationCommand, lambda _k, c: commands.put_nowait(c)
        )
        fleet.subscribe(
            keys.target_estimate(MISSION), TargetEstimate, lambda _k, e: estimates.append(e)
        )
        for vid in (1, 2, 3):
            fleet.declare_presence(keys.vehicle_presence(MISSION, vid))
        straggler.declare_presence(keys.vehicle_presence(MISSION, 4))
        station = GroundStation(config, gcs_bus)
        tasks.create_task(station.run(stop))
        assert await fleet.wait_matching(keys.vehicle(MISSION, 1, "state"), 10.0)
        agents = [tasks.create_task(_agent(fleet, vid, vid <= 3, fleet_on)) for vid in (1, 2, 3)]
        agents.append(tasks.create_task(_agent(straggler, 4, False, straggler_on)))
        try:
            async with asyncio.timeout(20):
                while (command := await commands.get()).members != (1, 2, 3, 4) or not estimates:
                    pass
            # the command steers around the *estimated* target, plus its velocity
            await asyncio.sleep(2.0)  # let the track converge (a duration, not a sync)
            while not commands.empty():  # the latest command, and the estimate it followed
                command = commands.get_nowait()
            est = next(e for e in reversed(estimates) if e.seq == command.seq)
            err = np.hypot(*(np.array(est.x[:2]) - truth(est.t)))
            assert err < 0.6, f"estimate {err:.2f} m off"
            assert np.hypot(*(np.array(est.x[2:]) - TARGET_V)) < 0.6
            expected = centre_velocity(
                np.array(command.centre),
                np.array(est.x[:2]),
                np.array(est.x[2:]),
                SCENARIO.guidance,
            )
            np.testing.assert_allclose(command.v_c[:2], expected[:2], atol=0.3)
            assert command.r_a == SCENARIO.laws.r_a and command.leader is None
            # vehicle 4 stops publishing: it leaves the formation after member_max_age
            straggler_on.clear()
            async with asyncio.timeout(5):
                while (await commands.get()).members != (1, 2, 3):
                    pass
            assert station.commands_sent > 10
            assert gcs_bus.drops == {}
        finally:
            fleet_on.clear()
            straggler_on.clear()
            stop.set()
            for task in agents:
                task.cancel()


def test_station_fuses_observations_and_follows_membership() -> None:
    asyncio.run(_station())


def test_station_config_is_validated() -> None:
    with pytest.raises(ValueError, match="rate: must be"):
        dataclasses.replace(StationConfig(scenario=SCENARIO), rate=0.0)


async def _search() -> None:
    """Observations of a stationary target stop: the track coasts, is lost, and the centre
    spirals out around the last estimate to the search radius; they resume: the track is
    confirmed again and the centre comes back to the orbit r_d."""
    pattern = TargetLostConfig(behaviour="search", growth=1.0, max_radius=5.0)
    formation = dataclasses.replace(  # two of the four vehicles: start after 1 s of staging
        SCENARIO.formation, on_target_lost=pattern, stage_timeout=1.0
    )
    scenario = dataclasses.replace(SCENARIO, formation=formation)  # field speed 1.5 m/s
    target = TARGET_P  # standing still
    r_d, speed = scenario.guidance.r_d, scenario.guidance.k_a * scenario.guidance.v0
    config = StationConfig(
        scenario=scenario, tracker=TrackerConfig(coast_after=0.5, lost_after=1.5)
    )
    endpoint = zenoh_endpoint()
    commands: asyncio.Queue[FormationCommand] = asyncio.Queue()
    statuses: list[str] = []
    stop, running, observing = asyncio.Event(), asyncio.Event(), asyncio.Event()
    running.set()
    observing.set()

    def radius(command: FormationCommand, around: np.ndarray = target) -> float:
        return float(np.hypot(*(np.array(command.centre[:2]) - around)))

    async with (
        Bus(BusConfig(listen=(endpoint,))) as gcs_bus,
        Bus(BusConfig(connect=(endpoint,))) as fleet,
        asyncio.TaskGroup() as tasks,
    ):
        fleet.subscribe(
            keys.formation_command(scenario.name),
            FormationCommand,
            lambda _k, c: commands.put_nowait(c),
        )
        fleet.subscribe(
            keys.target_estimate(scenario.name),
            TargetEstimate,
            lambda _k, e: statuses.append(e.status),
        )
        for vid in (1, 2):
            fleet.declare_presence(keys.vehicle_presence(scenario.name, vid))
        station = GroundStation(config, gcs_bus)
        tasks.create_task(station.run(stop))
        assert await fleet.wait_matching(keys.vehicle(scenario.name, 1, "observation"), 10.0)
        agents = [
            tasks.create_task(_agent(fleet, vid, observing, running, lambda _t: target))
            for vid in (1, 2)
        ]
        try:
            async with asyncio.timeout(20):  # the centre reaches the orbit around the target
                while abs(radius(await commands.get()) - r_d) > 0.3:
                    pass
            assert station.guidance == "tracking"
            observing.clear()
            async with asyncio.timeout(10):  # the track coasts, then is lost
                while (snap := station.snapshot()).guidance != "searching":
                    await commands.get()
            assert station.target is not None
            anchor = station.target[0]  # the last estimate
            async with asyncio.timeout(20):  # it spirals out to the search radius
                previous = await commands.get()
                while previous.t <= snap.t:
                    previous = await commands.get()
                while radius(command := await commands.get(), anchor) < pattern.max_radius - 0.2:
                    assert np.hypot(*command.v_c[:2]) <= speed + 1e-6
                    moved = np.hypot(*(np.array(command.centre) - previous.centre)[:2])
                    assert moved <= speed * (command.t - previous.t) + 1e-6  # continuous
                    assert radius(command, anchor) >= radius(previous, anchor) - 1e-3  # outwards
                    previous = command
            snap = station.snapshot()
            assert snap.guidance == "searching"
            assert "coasting" in statuses
            assert snap.search_radius == pattern.max_radius
            assert radius(command, anchor) < pattern.max_radius + 0.2
            assert np.hypot(*(anchor - target)) < 2.0  # coasted on the velocity estimate
            statuses.clear()
            observing.set()
            async with asyncio.timeout(20):  # seen again: back to the orbit
                while abs(radius(await commands.get()) - r_d) > 0.3:
                    pass
            assert station.guidance == "tracking" and "confirmed" in statuses
        finally:
            running.clear()
            stop.set()
            for task in agents:
                task.cancel()


def test_station_searches_while_the_target_is_lost_and_resumes_the_orbit() -> None:
    asyncio.run(_search())


async def _staging(timeout_case: bool) -> None:
    """Four agents report `staging` away from their start positions: the commands have no
    members and the centre waits. They arrive (all four, or three: then the staging
    timeout starts it): the formation starts with every live vehicle as a member."""
    formation = dataclasses.replace(SCENARIO.formation, stage_timeout=2.0)
    scenario = dataclasses.replace(SCENARIO, formation=formation)
    starts = scenario.start_positions()
    where = {vid: starts[vid - 1] + [3.0, 0.0, 0.0] for vid in (1, 2, 3, 4)}
    endpoint = zenoh_endpoint()
    commands: asyncio.Queue[FormationCommand] = asyncio.Queue()
    stop, running = asyncio.Event(), asyncio.Event()
    running.set()

    async def publish(bus: Bus) -> None:
        seq = 0
        while running.is_set():
            seq += 1
            for vid, p in where.items():
                bus.publish(keys.vehicle(MISSION, vid, "state"), VehicleState(
                    id=vid, t=bus_clock(), seq=seq, p=tuple(map(float, p)), v=(0.0, 0.0, 0.0),
                    autopilot="ardupilot", mode="GUIDED", armed=True, status="staging",
                ))  # fmt: skip
            await asyncio.sleep(0.1)  # the publication rate

    async with (
        Bus(BusConfig(listen=(endpoint,))) as gcs_bus,
        Bus(BusConfig(connect=(endpoint,))) as fleet,
        asyncio.TaskGroup() as tasks,
    ):
        fleet.subscribe(
            keys.formation_command(MISSION), FormationCommand, lambda _k, c: commands.put_nowait(c)
        )
        for vid in where:
            fleet.declare_presence(keys.vehicle_presence(MISSION, vid))
        station = GroundStation(StationConfig(scenario=scenario), gcs_bus)
        tasks.create_task(station.run(stop))
        assert await fleet.wait_matching(keys.vehicle(MISSION, 1, "state"), 10.0)
        tasks.create_task(publish(fleet))
        try:
            async with asyncio.timeout(10):
                while len(station.states) < 4:  # every vehicle heard, away from its start
                    await commands.get()
                for _ in range(10):
                    command = await commands.get()
                    assert command.members == () and command.v_c == (0.0, 0.0, 0.0)
                    assert command.centre == scenario.formation.centre_start
            assert station.snapshot().guidance == "staging"
            arrived = (1, 2, 3) if timeout_case else (1, 2, 3, 4)
            for vid in arrived:  # within stage_tolerance of the start
                where[vid] = starts[vid - 1] + [0.05, 0.0, 0.0]
            moved = bus_clock()
            async with asyncio.timeout(10):
                while not (command := await commands.get()).members:
                    pass
            assert command.members == (1, 2, 3, 4)  # the late one joins from where it is
            waited = command.t - moved
            if timeout_case:
                assert waited >= formation.stage_timeout - 0.2
            else:
                assert waited < formation.stage_timeout
        finally:
            running.clear()
            stop.set()


@pytest.mark.parametrize("timeout_case", [False, True], ids=["all-staged", "stage-timeout"])
def test_station_starts_the_formation_once_the_vehicles_are_staged(timeout_case: bool) -> None:
    asyncio.run(_staging(timeout_case))


def test_a_cue_is_orbited_as_a_cue_until_an_estimate_comes() -> None:
    """paper-4 has an operator's cue: before any estimate the centre orbits it and the
    guidance says "cued" (not "holding", which reads like a lost track); once the track is
    usable, "tracking"; a track lost after that holds over its last estimate."""
    scenario = load_scenario("paper-4")

    async def run() -> list[str]:
        modes = []
        async with Bus(BusConfig(listen=(zenoh_endpoint(),))) as bus:
            station = GroundStation(StationConfig(scenario=scenario), bus)
            station._guide(0.0, 0.0, usable=False)
            modes.append(station.guidance)
            station._cued = False  # as `step` does once an estimate is usable
            for t, usable in ((0.1, True), (0.2, False)):
                station._guide(t, 0.1, usable)
                modes.append(station.guidance)
        return modes

    assert asyncio.run(run()) == ["cued", "tracking", "holding"]
