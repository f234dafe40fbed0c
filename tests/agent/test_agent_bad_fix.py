"""Bad positions in flight: a relay rewrites the vehicle's GLOBAL_POSITION_INT into ones no
vehicle can be at (no fix, far off, out of range, too fast). The agent drops and counts
them, never crashes: it waits for a valid fix before it takes the vehicle over, and in the
air it holds (zero velocity setpoints, streaming) from its last good state, then flies the
formation again once the positions are good."""

from __future__ import annotations

import asyncio
from collections import Counter

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.agent.support import (
    Centre,
    agent_config,
    forward,
    ground_and_agent_buses,
    packed,
    publish_formation,
    relayed,
    until_status,
    watch,
)
from vehicle_link.agent import Agent
from vehicle_link.bus.schema import StatusEvent, VehicleState
from vehicle_link.failsafe import FailsafeParams
from vehicle_link.mavlink_io import Message
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(120)
MISSION = "bad-fix"
SCENARIO = load_scenario("paper-1")
FAILSAFE = FailsafeParams(t_cmd=1.0, t_lost=60.0, t_position=0.5)
#: Each bad kind: the reason the agent counts it under, and the fields changed (degE7, cm/s).
BAD = (
    ("no fix", {"lat": 0, "lon": 0}),
    ("too far", {"lat": round((SCENARIO.origin.lat + 10.0) * 1e7)}),
    ("not a position", {"lat": 950_000_000}),
    ("too fast", {"vx": 32_000}),
)


class BadFixes:
    """A `Relay.rewrite`: while `on`, the vehicle's GLOBAL_POSITION_INT become the BAD kinds
    in turn; `rewritten` counts them by reason, `enough` is set after `goal` of them."""

    def __init__(self, goal: int) -> None:
        self.on, self.goal = True, goal
        self.rewritten: Counter[str] = Counter()
        self.enough = asyncio.Event()

    def __call__(self, msg: Message) -> bytes:
        if not self.on or msg.get_type() != "GLOBAL_POSITION_INT":
            return forward(msg)
        reason, changes = BAD[self.rewritten.total() % len(BAD)]
        self.rewritten[reason] += 1
        if self.rewritten.total() >= self.goal:
            self.enough.set()
        fields = {name: getattr(msg, name) for name in msg.get_fieldnames()}
        return packed(mavlink.MAVLink_global_position_int_message(**(fields | changes)), msg)


def _positions_dropped(agent: Agent) -> Counter[str]:
    """The agent's GLOBAL_POSITION_INT drops by reason."""
    drops = agent.drops.items()
    return Counter({reason: n for (kind, reason), n in drops if kind == "GLOBAL_POSITION_INT"})


async def _fly_through_bad_fixes(flavour: str) -> None:
    stop = asyncio.Event()
    bad = BadFixes(goal=20)  # 1 s of positions at 20 Hz
    async with (
        relayed(flavour, SCENARIO, bad) as (fleet, _relay, url),
        ground_and_agent_buses() as (gcs, agent_bus),
        asyncio.TaskGroup() as tasks,
    ):
        states = watch(gcs, MISSION, 1, "state", VehicleState)
        events = watch(gcs, MISSION, 1, "status", StatusEvent)
        agent = Agent(agent_config(1, url, MISSION, SCENARIO, failsafe=FAILSAFE), agent_bus)
        running = tasks.create_task(agent.run(stop))
        publisher = tasks.create_task(
            publish_formation(gcs, MISSION, (1,), Centre((2.0, 2.0, 6.0)))
        )
        setpoints: asyncio.Queue[np.ndarray | None] = asyncio.Queue()
        vehicle = fleet.emulator.vehicles[0]
        vehicle.on_setpoint = lambda _t, s: setpoints.put_nowait(getattr(s, "velocity", None))
        try:
            # no valid fix yet: the agent waits for one, on the ground
            async with asyncio.timeout(20):
                await bad.enough.wait()
            assert agent.own is None and agent.status == "connecting"
            bad.on = False
            async with asyncio.timeout(40):
                while not ((s := await states.get()).status == "flying" and s.p[2] > 3.0):
                    pass
            # in the air: bad positions only, the agent holds from its last good state
            dropped, rewritten = _positions_dropped(agent).total(), bad.rewritten.total()
            bad.on = True
            async with asyncio.timeout(FAILSAFE.t_position + 0.5):
                holding = await until_status(events, "holding")
            assert holding.detail.startswith("no valid position for")
            async with asyncio.timeout(10):
                while not (
                    (v := await setpoints.get()) is not None
                    and np.linalg.norm(v) < 1e-6
                    and np.linalg.norm(fleet.emulator.fleet.v[0]) < 0.1
                ):
                    pass  # zero velocity setpoints until the vehicle stands still
            assert set(_positions_dropped(agent)) == {reason for reason, _ in BAD}
            # good positions again: the formation resumes
            bad.on = False
            async with asyncio.timeout(5):
                await until_status(events, "flying")
            assert not running.done()
            in_flight = bad.rewritten.total() - rewritten
            in_agent = _positions_dropped(agent).total() - dropped
            assert in_flight - 2 <= in_agent <= in_flight  # a couple may be in transit
        finally:
            publisher.cancel()
            stop.set()


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_bad_positions_are_dropped_and_counted_and_the_agent_holds_then_resumes(
    flavour: str,
) -> None:
    asyncio.run(_fly_through_bad_fixes(flavour))
