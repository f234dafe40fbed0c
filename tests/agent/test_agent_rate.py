"""The control loop's achieved rate: the setpoints one agent streams, counted as the emulator
receives them, over a window of the test loop's clock. Every deadline of the loop gives a
setpoint, or one counted late in the agent's drops when the process was too busy for it
(this machine is shared: those are accounted for, not assumed away)."""

from __future__ import annotations

import asyncio

import pytest

from tests.agent.support import (
    Centre,
    agent_config,
    emulated,
    ground_and_agent_buses,
    publish_formation,
    until_status,
    watch,
)
from vehicle_link.agent import SETPOINT, Agent
from vehicle_link.bus.schema import StatusEvent
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(60)
MISSION = "agent-rate"
SCENARIO = load_scenario("paper-1")
WINDOW = 3.0  # s of setpoints counted
COMMAND_RATE = 10.0  # Hz, `publish_formation`'s


async def _setpoint_rate(flavour: str, rate: float, commanded: bool) -> tuple[float, float]:
    """Setpoints per second the emulator received from one agent streaming at `rate` Hz,
    with formation commands during the window if `commanded`; and the same with the
    setpoints counted late added. PX4 is measured on the ground (it launches on request
    only), ArduCopter in the air: it gets no setpoint before its take-off has climbed."""
    stop = asyncio.Event()
    clock = asyncio.get_running_loop().time
    arrivals: list[tuple[float, int]] = []  # (s, late setpoints so far)
    counted = asyncio.Event()
    async with (
        emulated(flavour, 1, SCENARIO) as (emulator, urls),
        ground_and_agent_buses() as (gcs, agent_bus),
        asyncio.TaskGroup() as tasks,
    ):
        events = watch(gcs, MISSION, 1, "status", StatusEvent)
        ground = flavour == "px4"
        launch = "on-request" if ground else "auto"
        config = agent_config(1, urls[0], MISSION, SCENARIO, rate=rate, launch=launch)
        agent = Agent(config, agent_bus)

        def arrived(_t: float, _setpoint: object) -> None:
            arrivals.append((clock(), agent.drops[(SETPOINT, "late")]))
            if arrivals[-1][0] - arrivals[0][0] >= WINDOW:
                counted.set()

        tasks.create_task(agent.run(stop))
        publishing = (
            tasks.create_task(publish_formation(gcs, MISSION, (1,), Centre((0.0, 0.0, 5.0))))
            if commanded or not ground
            else None
        )
        try:
            async with asyncio.timeout(30):
                await until_status(events, "ready" if ground else "flying")  # streaming
                if publishing is not None and not commanded:
                    publishing.cancel()  # the loop's own rate (it holds after t_cmd)
                emulator.vehicles[0].on_setpoint = arrived
                await counted.wait()
        finally:
            stop.set()
            if publishing is not None:
                publishing.cancel()
    (t0, late0), (t1, late1) = arrivals[0], arrivals[-1]
    sent = len(arrivals) - 1
    return sent / (t1 - t0), (sent + late1 - late0) / (t1 - t0)


@pytest.mark.parametrize(
    ("flavour", "rate", "commanded"),
    [("ardupilot", 20.0, False), ("px4", 50.0, False), ("ardupilot", 20.0, True)],
)
def test_the_control_loop_streams_at_the_configured_rate(
    flavour: str, rate: float, commanded: bool
) -> None:
    """Sent and late setpoints add up to the rate (within 3 %), most of them sent; each
    formation command (10 Hz) may add a step, never more."""
    achieved, accounted = asyncio.run(_setpoint_rate(flavour, rate, commanded))
    extra = COMMAND_RATE if commanded else 0.0
    assert 0.97 * rate <= accounted <= 1.03 * (rate + extra), (achieved, accounted)
    assert achieved >= 0.8 * rate, (achieved, accounted)
