"""The live view in a real 80x24 pseudo-terminal: `swarm gcs` runs with the terminal as its
stdin, stdout and stderr, a test bus plays 4, then 12 agents (presence and states), pyte
turns what the process writes into the 80x24 screen, and keys are typed on the terminal.
Every id and status, the key line, the y/N questions and a guarded quit show on it."""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import os
import pty
import struct
import sys
import termios
from collections.abc import AsyncIterator, Callable

import pyte
import pytest

from tests.gcs.screen_check import shows
from tests.netutil import zenoh_endpoint
from vehicle_link.bus import keys
from vehicle_link.bus.schema import ActionRequest, StatusEvent, VehicleState, bus_clock
from vehicle_link.bus.zenoh_io import Bus, BusConfig

pytestmark = pytest.mark.timeout(120)
MISSION = "paper-1"
ROWS, COLS = 24, 80
KEY_LINE = "keys: t arm-takeoff · s start · h hold · l land · r rtl · q quit"
FOR_ALL = "for all vehicles · select: an id, Enter · a all"
FLIGHT = ("flying", "staging", "holding", "taking-off", "landing", "flying")
GROUND = ("landed", "ready")


class Terminal:
    """A pseudo-terminal of ROWS x COLS whose output pyte keeps as a screen."""

    def __init__(self) -> None:
        self.master, self.slave = pty.openpty()
        fcntl.ioctl(self.slave, termios.TIOCSWINSZ, struct.pack("HHHH", ROWS, COLS, 0, 0))
        self.screen = pyte.Screen(COLS, ROWS)
        self.stream = pyte.ByteStream(self.screen)
        asyncio.get_running_loop().add_reader(self.master, self._read)

    def _read(self) -> None:
        with contextlib.suppress(OSError):  # EIO once the process closed its end
            self.stream.feed(os.read(self.master, 65536))

    def text(self) -> str:
        return "\n".join(line.rstrip() for line in self.screen.display)

    def press(self, key: str) -> None:
        os.write(self.master, key.encode())

    async def until(self, what: str, shown: Callable[[str], bool], timeout: float = 20.0) -> str:
        """The screen once `shown` holds for it; fails with the screen after timeout s."""
        deadline = asyncio.get_running_loop().time() + timeout
        while not shown(text := self.text()):
            if asyncio.get_running_loop().time() > deadline:
                pytest.fail(f"not on the {COLS}x{ROWS} screen: {what}\n{text}")
            await asyncio.sleep(0.1)
        return text

    def close(self) -> None:
        asyncio.get_running_loop().remove_reader(self.master)
        os.close(self.master)


def fleet(n: int, flying: bool = True) -> dict[int, str]:
    statuses = FLIGHT if flying else GROUND
    return {vid: statuses[vid % len(statuses)] for vid in range(1, n + 1)}


@contextlib.asynccontextmanager
async def gcs_on_a_terminal() -> AsyncIterator[
    tuple[Terminal, dict[int, str], asyncio.subprocess.Process, Bus]
]:
    """`swarm gcs` on an 80x24 terminal, the statuses (by id) the test agents publish four
    times a second (change them to change the fleet), and the agents' bus session."""
    endpoint = zenoh_endpoint()
    term = Terminal()
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    env["TERM"] = "xterm-256color"
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "gcs", "--mission", MISSION, "--zenoh-listen", endpoint,
        stdin=term.slave, stdout=term.slave, stderr=term.slave, env=env,
    )  # fmt: skip
    os.close(term.slave)
    statuses: dict[int, str] = {}
    try:
        async with Bus(BusConfig(connect=(endpoint,))) as agents:

            async def publish() -> None:
                declared: set[int] = set()
                for seq in range(1, 10**6):
                    for vid, status in list(statuses.items()):
                        if vid not in declared:
                            agents.declare_presence(keys.vehicle_presence(MISSION, vid))
                            declared.add(vid)
                        armed = status not in GROUND
                        state = VehicleState(
                            id=vid, t=bus_clock(), seq=seq, p=(float(vid), 0.0, 10.0 * armed),
                            v=(0.0, 0.0, 0.0), autopilot="ardupilot", mode="GUIDED",
                            armed=armed, status=status, battery=0.9,
                        )  # fmt: skip
                        agents.publish(keys.vehicle(MISSION, vid, "state"), state)
                    await asyncio.sleep(0.25)

            assert await agents.wait_matching(keys.vehicle(MISSION, 1, "state"), 30.0)
            publisher = asyncio.create_task(publish())
            try:
                yield term, statuses, proc, agents
            finally:
                publisher.cancel()
    finally:
        if proc.returncode is None:
            proc.kill()
        await proc.wait()
        term.close()


async def _exits(proc: asyncio.subprocess.Process, timeout: float = 15.0) -> int:
    async with asyncio.timeout(timeout):
        return await proc.wait()


def test_4_then_12_vehicles_ids_status_keys_and_questions_fit_80x24() -> None:
    async def run() -> str:
        async with gcs_on_a_terminal() as (term, statuses, proc, agents):
            statuses.update(fleet(4))
            await term.until("4 vehicles", lambda t: "4 vehicles" in t and shows(t, statuses))
            text = await term.until("the key line", lambda t: KEY_LINE in t)
            assert "│" in text and "link age" in text  # a table, not the summary
            term.press("h")  # it asks, on the screen
            await term.until("h's question", lambda t: "hold all 4 vehicles of mission "
                             "paper-1? [y/N]" in t)  # fmt: skip
            term.press("n")
            await term.until("the cancel", lambda t: "hold cancelled" in t and KEY_LINE in t)
            requests: asyncio.Queue[ActionRequest] = asyncio.Queue()
            agents.subscribe(
                keys.action(MISSION), ActionRequest, lambda _k, r: requests.put_nowait(r)
            )
            term.press("2\r")  # vehicle 2 selected, then held
            await term.until("the selection", lambda t: "for vehicle 2 · select" in t)
            term.press("h")
            await term.until("the question for 2", lambda t: "hold vehicle 2 of mission "
                             "paper-1? [y/N]" in t)  # fmt: skip
            term.press("y")
            await term.until("sent", lambda t: "sent hold (request 1)" in t)
            async with asyncio.timeout(10):
                request = await requests.get()
            assert (request.action, request.vehicles, request.origin) == ("hold", (2,), "swarm gcs")
            answer = StatusEvent(id=2, t=bus_clock(), seq=1, status="holding",
                                 detail="hold from swarm gcs: holding position")  # fmt: skip
            agents.publish(keys.vehicle(MISSION, 2, "status"), answer)
            await term.until("the outcome", lambda t: "hold vehicle 2: done" in t)
            term.press("a")
            await term.until("all again", lambda t: FOR_ALL in t)
            statuses.update(fleet(12))
            screen = await term.until("12 vehicles", lambda t: "12 vehicles" in t
                                      and shows(t, statuses) and KEY_LINE in t)  # fmt: skip
            term.press("l")
            await term.until("l's question", lambda t: "land all 12 vehicles of mission "
                             "paper-1? [y/N]" in t and shows(t, statuses))  # fmt: skip
            term.press("n")
            airborne = sum(status not in GROUND for status in statuses.values())
            term.press("q")  # vehicles in the air: q asks first
            await term.until("the quit question", lambda t: f"quit? {airborne} vehicles are "
                             "airborne and get no more commands [y/N]" in t)  # fmt: skip
            term.press("n")
            await term.until("quit cancelled", lambda t: "quit cancelled" in t)
            assert proc.returncode is None
            term.press("q")
            term.press("y")
            assert await _exits(proc) == 0
            return screen

    screen = asyncio.run(run())
    print(screen)  # the 12-vehicle screen, for the record (-s shows it)


def test_q_quits_at_once_with_every_vehicle_on_the_ground() -> None:
    async def run() -> None:
        async with gcs_on_a_terminal() as (term, statuses, proc, _):
            statuses.update(fleet(4, flying=False))
            await term.until("4 landed vehicles", lambda t: shows(t, statuses) and KEY_LINE in t)
            term.press("q")
            assert await _exits(proc) == 0

    asyncio.run(run())
