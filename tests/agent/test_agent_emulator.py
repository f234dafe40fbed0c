"""One agent over real sockets: the emulator (MAVLink over TCP/UDP loopback) and real Zenoh
peers on 127.0.0.1. A test publisher plays the ground station's formation command."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from tests.agent.support import emulated, ground_and_agent_buses
from vehicle_link.agent import Agent, AgentConfig
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand, StatusEvent, VehicleState, bus_clock, encode
from vehicle_link.bus.zenoh_io import Bus
from vehicle_link.control import ControlParams
from vehicle_link.failsafe import FailsafeParams
from vehicle_link.mavlink_io import LinkConfig
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(120)
MISSION = "agent-test"
SCENARIO = load_scenario("paper-1")
CENTRE = np.array([0.0, 0.0, 10.0])
R_A = 2.0
#: Radial stiffness 2 k_s r_a^2 = 8 1/s: stable with a 20 Hz loop on 20 Hz telemetry (the
#: paper's k_s = 5 gives 40 1/s, which needs the 50 Hz loop of the reference scenarios).
K_S = 1.0


V_C = np.array([0.5, 0.0, 0.0])  # the centre drifts east, so a holding vehicle is visible


def centre_at(t: float, t0: float) -> np.ndarray:
    """The commanded centre at bus time t of a flight that started at t0."""
    return CENTRE + V_C * (t - t0)


def _command(seq: int, t0: float) -> FormationCommand:
    t = bus_clock()
    return FormationCommand(
        t=t,
        seq=seq,
        centre=tuple(centre_at(t, t0)),
        v_c=tuple(V_C),
        a_c=(0.0, 0.0, 0.0),
        members=(1,),
        r_a=R_A,
        k_s=K_S,
        k_r=SCENARIO.laws.k_r,
        saturation=SCENARIO.laws.saturation,
    )


async def _publish_commands(bus: Bus, running: asyncio.Event, t0: float) -> None:
    """The ground station's command at 10 Hz while `running` is set."""
    seq = 0
    while True:
        await running.wait()
        seq += 1
        bus.publish(keys.formation_command(MISSION), _command(seq, t0))
        await asyncio.sleep(0.1)  # the command rate


async def _fly_to_formation_then_hold(flavour: str) -> None:
    failsafe = FailsafeParams(t_cmd=1.0, t_lost=30.0)
    stop, publishing = asyncio.Event(), asyncio.Event()
    states: asyncio.Queue[VehicleState] = asyncio.Queue()
    events: asyncio.Queue[StatusEvent] = asyncio.Queue()
    async with emulated(flavour, 1, SCENARIO) as (emulator, urls):
        config = AgentConfig(
            vehicle_id=1,
            mission=MISSION,
            link=LinkConfig(urls[0]),
            origin=SCENARIO.origin,
            control=ControlParams(envelope=SCENARIO.envelope, avoidance=SCENARIO.avoidance),
            failsafe=failsafe,
        )
        async with (
            ground_and_agent_buses() as (gcs_bus, agent_bus),
            asyncio.TaskGroup() as tasks,
        ):
            gcs_bus.subscribe(
                keys.vehicle(MISSION, 1, "state"), VehicleState, lambda _k, s: states.put_nowait(s)
            )
            gcs_bus.subscribe(
                keys.vehicle(MISSION, 1, "status"), StatusEvent, lambda _k, e: events.put_nowait(e)
            )
            agent = Agent(config, agent_bus)
            tasks.create_task(agent.run(stop))
            t0 = bus_clock()
            publisher = tasks.create_task(_publish_commands(gcs_bus, publishing, t0))
            publishing.set()
            try:
                # the vehicle reaches the sphere around the commanded centre and stays there
                on_sphere = 0
                async with asyncio.timeout(60):
                    while on_sphere < 20:
                        state = await states.get()
                        r = np.linalg.norm(np.array(state.p) - centre_at(state.t, t0))
                        on_sphere = on_sphere + 1 if abs(r - R_A) < 0.15 else 0
                assert state.status == "flying" and state.armed
                # the ground station goes quiet: the agent holds within T_cmd + 0.5 s
                publishing.clear()
                quiet = asyncio.get_running_loop().time()
                async with asyncio.timeout(10):
                    while (await events.get()).status != "holding":
                        pass
                assert asyncio.get_running_loop().time() - quiet < failsafe.t_cmd + 0.5
                assert np.linalg.norm(state.v) > 0.3  # it was following the centre
                async with asyncio.timeout(10):
                    while (state := await states.get()).status != "holding" or (
                        np.linalg.norm(state.v) > 0.1
                    ):
                        pass
                # the command comes back: the formation resumes
                publishing.set()
                async with asyncio.timeout(10):
                    while (await events.get()).status != "flying":
                        pass
                assert agent.setpoints_sent > 0
                assert gcs_bus.drops == {}
                # garbage, truncated and wrong-version payloads on every key the agent reads
                command_key = keys.formation_command(MISSION)
                state_key = keys.vehicle(MISSION, 9, "state")
                action_key = keys.action(MISSION)
                good = encode(_command(10**6, t0))
                for key in (command_key, state_key, action_key):
                    gcs_bus.put_raw(key, b"\x00\xff garbage")
                    gcs_bus.put_raw(key, good[:-3])
                    gcs_bus.put_raw(key, good.replace(b"_schema\x01", b"_schema\x07"))
                async with asyncio.timeout(10):
                    while sum(agent_bus.drops.values()) < 9:
                        await states.get()
                for key in (command_key, state_key, action_key):
                    assert agent_bus.drops[(key, "not msgpack")] == 2
                    assert agent_bus.drops[(key, "wrong version")] == 1
                assert (await states.get()).status == "flying"  # and it keeps flying
                # the vehicle goes silent: link-lost within 3.5 s
                await emulator.close()
                silent = asyncio.get_running_loop().time()
                async with asyncio.timeout(10):
                    while (await events.get()).status != "link-lost":
                        pass
                assert asyncio.get_running_loop().time() - silent < 3.5
                # stopped while it waits for the vehicle's heartbeat to come back: it stops
                # then, not at the end of its connect timeout (a UDP link's wait took 30 s)
                stop.set()
                async with asyncio.timeout(config.connect_timeout / 3):
                    while (await events.get()).status != "stopped":
                        pass
            finally:
                publisher.cancel()
                stop.set()


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_agent_flies_to_the_formation_holds_and_resumes(
    flavour: str, caplog: pytest.LogCaptureFixture
) -> None:
    asyncio.run(_fly_to_formation_then_hold(flavour))
    # the bus drops are in the agent's log (at the latest when it stops), key by key
    logged = [r.getMessage() for r in caplog.records if r.getMessage().startswith("bus dropped")]
    assert logged, "no bus drops logged"
    last = logged[-1]
    assert f"{keys.action(MISSION)} wrong version: 1" in last
    assert f"{keys.formation_command(MISSION)} not msgpack: 2" in last
