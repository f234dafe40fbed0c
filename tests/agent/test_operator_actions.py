"""Operator actions over real sockets: two agents (launch on request, one process, one
shared bus feed) with the emulator and real Zenoh peers; a test publisher plays the ground
station's formation command and its ActionRequests. arm-takeoff launches both; hold stops
one (velocity ~0) while the other keeps following the moving centre; start resumes it;
land for all lands both (the emulator reports them on the ground, disarmed). Then the real
`swarm action` command against such agents: it waits for arm-takeoff's climb, and says
why a second arm-takeoff is refused, with a non-zero exit."""

from __future__ import annotations

import asyncio
import itertools
import subprocess
import sys

import numpy as np
import pytest

from tests.agent.support import (
    R_A,
    Centre,
    agent_config,
    ground_and_agent_buses,
    publish_formation,
    serving,
    until_status,
    watch,
)
from tests.netutil import zenoh_endpoint
from tests.procs import finished
from vehicle_link.agent import Agent, AgentConfig, MissionFeed
from vehicle_link.bus import keys
from vehicle_link.bus.schema import ActionRequest, StatusEvent, VehicleState, bus_clock
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.failsafe import FailsafeParams
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(420)
#: Bounds (s) of the test's stages: generous (shared cores); the test is about what
#: happens, not how fast.
READY, AIRBORNE, HELD, RESUMED, LANDED = 60, 150, 40, 80, 120
MISSION = "actions"
SCENARIO = load_scenario("paper-1")

#: The formation centre's start (m, ENU) and velocity (m/s): it drifts east, so a held
#: vehicle shows. Each flight starts its own (`_centre`): one made at import drifted with
#: the suite, 0.4 m/s from collection, and the agents flew some 100 m to meet it (77-80 s
#: a test in the whole suite, 24-35 s alone).
START, DRIFT = (0.0, 0.0, 10.0), (0.4, 0.0, 0.0)


def _centre() -> Centre:
    """The drifting centre, at START now."""
    return Centre(START, v=DRIFT)


IDS = (1, 2)


def _on_request(urls: list[str], mission: str) -> list[AgentConfig]:
    """The agents of IDS on `urls`, launched on an operator's arm-takeoff only, with a
    failsafe that holds 1 s after the last command and lands after 60 s."""
    return [
        agent_config(vid, url, mission, SCENARIO, launch="on-request",
                     failsafe=FailsafeParams(t_cmd=1.0, t_lost=60.0))
        for vid, url in zip(IDS, urls, strict=True)
    ]  # fmt: skip


async def _actions(flavour: str) -> None:
    stop = asyncio.Event()
    centre = _centre()
    seq = itertools.count(1)
    async with serving(flavour, 2, SCENARIO) as (fleet, urls):
        configs = _on_request(urls, MISSION)
        async with (
            ground_and_agent_buses() as (gcs, agents_bus),
            asyncio.TaskGroup() as tasks,
        ):
            states = watch(gcs, MISSION, "*", "state", VehicleState)
            events = watch(gcs, MISSION, "*", "status", StatusEvent)
            latest: dict[int, VehicleState] = {}

            def request(action: str, *vehicles: int) -> None:
                gcs.publish(keys.action(MISSION), ActionRequest(
                    t=bus_clock(), seq=next(seq), action=action, vehicles=vehicles, origin="test",
                ))  # fmt: skip

            async def until_events(status: str, ids: tuple[int, ...], detail: str = "") -> None:
                """Until each of `ids` has published `status` with `detail` in its detail."""
                waiting = set(ids)
                while waiting:
                    event = await events.get()
                    if event.status == status and detail in event.detail:
                        waiting.discard(event.id)

            async def until_states(done: dict[int, object]) -> None:
                """Until each vehicle's state has satisfied its predicate 10 times in a row."""
                counts = dict.fromkeys(done, 0)
                while min(counts.values()) < 10:
                    state = await states.get()
                    latest[state.id] = state
                    if state.id in done:
                        good = done[state.id](state)  # type: ignore[operator]
                        counts[state.id] = counts[state.id] + 1 if good else 0

            def on_sphere(state: VehicleState) -> bool:
                r = float(np.linalg.norm(np.subtract(state.p, centre.at(state.t))))
                return state.status == "flying" and abs(r - R_A) < 0.2

            def speed(state: VehicleState) -> float:
                return float(np.linalg.norm(state.v))

            feed = MissionFeed(agents_bus, MISSION)  # shared, as `swarm agent --all` does
            for config in configs:
                tasks.create_task(Agent(config, agents_bus, feed=feed).run(stop))
            publisher = tasks.create_task(publish_formation(gcs, MISSION, IDS, centre))
            try:
                async with asyncio.timeout(READY):
                    await until_events("ready", IDS)
                # commands flow, yet nobody takes off before arm-takeoff
                assert all(not s.armed for s in latest.values())
                request("arm-takeoff")
                async with asyncio.timeout(AIRBORNE):
                    await until_events("taking-off", IDS, "launched, MAV_RESULT_ACCEPTED")
                    await until_states({vid: on_sphere for vid in IDS})
                request("hold", 1)
                async with asyncio.timeout(HELD):
                    await until_events("holding", (1,), "operator hold")
                    await until_states({
                        1: lambda s: s.status == "holding" and speed(s) < 0.1,
                        2: lambda s: s.status == "flying" and speed(s) > 0.3,
                    })  # fmt: skip
                request("start", 1)
                async with asyncio.timeout(RESUMED):
                    await until_events("flying", (1,))
                    await until_states({vid: on_sphere for vid in IDS})
                request("land")
                async with asyncio.timeout(LANDED):
                    await until_events("landing", IDS, "land from test: land MAV_RESULT_ACCEPTED")
                    await until_events("landed", IDS)
                vehicles = fleet.emulator.fleet
                for i in range(2):
                    assert not vehicles.armed[i] and vehicles.on_ground(i)
            finally:
                publisher.cancel()
                stop.set()


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_operator_hold_start_and_land(flavour: str) -> None:
    asyncio.run(_actions(flavour))


async def _swarm_action(endpoint: str, action: str, *args: str) -> tuple[int, str, str]:
    """`swarm action ACTION --id 1 --id 2 ARGS --yes` on the scenario's mission, run to its end."""
    ids = [arg for vid in IDS for arg in ("--id", str(vid))]
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "action", action, *ids, *args, "--mission",
        SCENARIO.name, "--yes", "--zenoh-connect", endpoint,
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    return await finished(proc, AIRBORNE + 30)


async def _swarm_action_outcomes() -> None:
    stop = asyncio.Event()
    mission = SCENARIO.name  # what `swarm action --mission paper-1` addresses
    endpoint = zenoh_endpoint()
    async with serving("ardupilot", 2, SCENARIO) as (_fleet, urls):
        configs = _on_request(urls, mission)
        async with (
            Bus(BusConfig(listen=(endpoint,))) as gcs,
            Bus(BusConfig(connect=(endpoint,))) as agents_bus,
            asyncio.TaskGroup() as tasks,
        ):
            feed = MissionFeed(agents_bus, mission)
            queues = {vid: watch(gcs, mission, vid, "status", StatusEvent) for vid in IDS}
            for config in configs:
                tasks.create_task(Agent(config, agents_bus, feed=feed).run(stop))
            publisher = tasks.create_task(publish_formation(gcs, mission, IDS, _centre()))
            try:
                async with asyncio.timeout(READY):
                    for queue in queues.values():
                        await until_status(queue, "ready")
                rc, out, err = await _swarm_action(
                    endpoint, "arm-takeoff", "--timeout", f"{AIRBORNE}"
                )
                assert rc == 0, (out, err)
                for vid in IDS:  # the answer under way is shown, the outcome is the climb
                    assert (
                        f"vehicle {vid}: taking-off (arm-takeoff from swarm action: arming)" in out
                    )
                    assert f"vehicle {vid}: arm-takeoff done: launched, MAV_RESULT_ACCEPTED" in out
                rc, out, err = await _swarm_action(endpoint, "arm-takeoff")
                assert rc == 1
                for vid in IDS:
                    refused = "arm-takeoff failed: refused, not on the ground (flying)"
                    assert f"swarm: vehicle {vid}: {refused}" in err, err
                rc, out, err = await _swarm_action(endpoint, "land", "--timeout", f"{LANDED}")
                assert rc == 0, (out, err)
                for vid in IDS:
                    assert f"vehicle {vid}: land done: land MAV_RESULT_ACCEPTED" in out
            finally:
                publisher.cancel()
                stop.set()


def test_swarm_action_waits_for_the_outcomes_of_real_agents() -> None:
    asyncio.run(_swarm_action_outcomes())
