"""The ground station over real Zenoh peers: test publishers play four agents (presence,
states, camera observations of a moving target); the station fuses the observations and
publishes formation commands whose members follow presence and state age."""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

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

pytestmark = pytest.mark.timeout(60)
SCENARIO = load_scenario("paper-2")
MISSION = SCENARIO.name
T0 = bus_clock()
TARGET_P, TARGET_V = np.array([5.0, 5.0]), np.array([2.0, -2.0])


def truth(t: float) -> np.ndarray:
    return TARGET_P + TARGET_V * (t - T0)


async def _agent(bus: Bus, vid: int, observes: bool, running: asyncio.Event) -> None:
    """A fake agent: flying state at 10 Hz and, for observers, noisy observations."""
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
        if observes:
            p = truth(t) + rng.normal(0.0, 0.5, 2)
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
