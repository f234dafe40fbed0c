"""The control loop of the agents of one process (`swarm agent` hosts one, `--all` many):
one schedule for all of them, and their formation setpoints in one whole-swarm law step
per tick (`vehicle_link.control.fleet_setpoints`) instead of one law step per agent. Each
agent keeps its own MAVLink link, bus identity, failsafe decision and envelope: a tick
asks each agent for its step (`Agent.prepare`), computes the setpoints the pending ones
need together, per formation command, and hands each agent its row (`Agent.finish`).

The schedule: deadlines `rate` Hz apart, each one period after the one before, and a tick
at once when woken (a formation command, an operator's hold or start) in between. It
starts again one period after a tick that was woken early or came a whole period late:
at most one tick per period plus one per wake-up. The deadlines a late tick passed are
counted in every agent's `drops` as late setpoints; a tick STALL s or more after the one
before is reported by every agent (`Agent._stalled`).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from typing import TYPE_CHECKING

from vehicle_link.bus.schema import FormationCommand
from vehicle_link.clock import clock
from vehicle_link.control import Swarm, fleet_setpoints
from vehicle_link.laws.command_law import Command

if TYPE_CHECKING:
    from vehicle_link.agent import Agent, MissionFeed, Pending

#: Seconds between two ticks from which the agents report a stall: the process or its event
#: loop did not run, no setpoints went out (the autopilot's setpoint timeout may trip).
STALL = 0.5
#: The message setpoints go out in (`Autopilot.send_velocity`).
SETPOINT = "SET_POSITION_TARGET_LOCAL_NED"


def row_of(out: Command, n: int) -> Command:
    """Row n of a Command, as a one-row Command."""
    k = slice(n, n + 1)
    return Command(
        out.v[k], out.a[k], out.turn[k], out.clipped[k], out.v_formation[k], out.steered[k]
    )


class Stepper:
    """Steps the agents of a MissionFeed (`feed.agents`) while at least one of them is
    inside `async with stepper.stepping(rate, stop)` (its flight)."""

    def __init__(self, feed: MissionFeed) -> None:
        self.feed = feed
        self.period = 0.0  # s, the agents' 1/rate
        self._wake = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._inside = 0

    def wake(self) -> None:
        """Tick at once (a formation command, an operator's hold or start)."""
        self._wake.set()

    @contextlib.asynccontextmanager
    async def stepping(self, rate: float, stop: asyncio.Event) -> AsyncIterator[None]:
        """The loop runs while some agent is inside: the first one in starts it at `rate`
        Hz, the last one out stops it and waits for it. ValueError for a rate other than
        the loop's (the agents of one process step together)."""
        if self._inside and abs(1.0 / rate - self.period) > 1e-12:
            raise ValueError(
                f"rate: the agents of one process step together, at {1.0 / self.period:g} "
                f"Hz, not {rate:g} Hz"
            )
        self._inside += 1
        if self._task is None:
            self.period = 1.0 / rate
            self._task = asyncio.ensure_future(self._loop(stop))
        try:
            yield
        finally:
            self._inside -= 1
            if self._inside == 0 and self._task is not None:
                task, self._task = self._task, None
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task

    async def watch(self) -> None:
        """Until the loop ends: at stop, or by an error, raised here (an agent that flies
        beside it fails with it rather than stay unstepped)."""
        if self._task is not None:
            await asyncio.shield(self._task)

    def tick(self) -> None:
        """One step of every agent: prepared, the pending ones' setpoints computed
        together per formation command and sent, then their states published."""
        pending: dict[int, list[tuple[Agent, Pending]]] = {}
        for agent in list(self.feed.agents.values()):
            step = agent.prepare()
            if step is not None:
                pending.setdefault(id(step.command), []).append((agent, step))
        for group in pending.values():
            command: FormationCommand = group[0][1].command
            params = group[0][0].config.control
            rows = [step.row for _, step in group]
            out, p, u = fleet_setpoints(rows, command, self.feed.states, params)
            for n, (agent, step) in enumerate(group):
                agent.finish(step, row_of(out, n), Swarm(p, u, n))
        for group in pending.values():  # the states once every setpoint is on its way
            for agent, _ in group:
                agent.publish_state()

    async def _loop(self, stop: asyncio.Event) -> None:
        now_s = clock().monotonic
        period = self.period
        due = began = now_s()
        while not stop.is_set():
            agents = list(self.feed.agents.values())
            if (gap := now_s() - began) >= STALL:
                await asyncio.gather(*(agent.stalled(gap) for agent in agents))
            self._wake.clear()
            began = now_s()
            self.tick()
            now = now_s()
            late = now - due
            if 0.0 <= late < period:
                due += period
            else:
                if late > 0.0:  # the process was busy: the deadlines passed are not made up
                    for agent in agents:
                        agent.drops[(SETPOINT, "late")] += int(late // period)
                due = now + period
            for agent in agents:
                agent.drop_log.tick(now)
            self.feed.drop_log.tick(now)
            with contextlib.suppress(TimeoutError):
                async with clock().timeout(due - now_s()):
                    await self._wake.wait()
