"""Another ground station on the same vehicle must not starve the agent: MAVProxy asks the
autopilot for every stream at 4 Hz (REQUEST_DATA_STREAM, MAV_DATA_STREAM_ALL), which on
ArduPilot replaces the agent's GLOBAL_POSITION_INT rate on the link they share (one rate
per message per link: MAVProxy forwarding to the agent, or both on one telemetry radio).
The agent measures the rate window by window, asks again, and says so once.

On separate ports of a real ArduCopter the rates are kept per port: on SITL, SERIAL1 (TCP
5762) set to 4 Hz with SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM left SERIAL0's 20 Hz
GLOBAL_POSITION_INT as it was. So this is tested on the emulator only, whose TCP server
shares one set of rates between its clients, as one shared link does."""

from __future__ import annotations

import asyncio
import logging
import re
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.agent.support import agent_config, emulated, ground_and_agent_buses, watch
from vehicle_link.agent import Agent
from vehicle_link.bus.schema import StatusEvent
from vehicle_link.mavlink_io import LinkConfig, MavlinkLink
from vehicle_link.mission.loader import load_scenario
from vehicle_link.stream_watch import WINDOW, RateWatch, Verdict

pytestmark = pytest.mark.timeout(90)
MISSION = "stream-watch"
SCENARIO = load_scenario("paper-1")
RATE = 20.0  # Hz, the agent's control rate: its GLOBAL_POSITION_INT
STARVED_AT = re.compile(r"GLOBAL_POSITION_INT at (\d+\.\d) Hz, wanted 20: asked again")


def test_a_starved_stream_is_reported_once_per_fall() -> None:
    """Windows of 2 s at 20, 4, 4, 14 (between the thresholds: still starved), 18, 4 Hz."""
    watch, now, count = RateWatch(20.0), 0.0, 0
    assert watch.measure(now, count) is None  # the first call begins a window
    verdicts = []
    for hz in (20, 4, 4, 14, 18, 4):
        now, count = now + WINDOW, count + round(hz * WINDOW)
        verdicts.append(watch.measure(now, count))
    assert verdicts == [None, Verdict.FELL, Verdict.LOW, None, Verdict.BACK, Verdict.FELL]
    assert watch.rate == pytest.approx(4.0)
    # a window ending 1 s late (the agent was stopped, its count lags): no rate, a new one
    now += 2 * WINDOW + 1.0
    assert watch.measure(now, count) is None
    assert watch.measure(now + WINDOW, count) is Verdict.LOW
    watch.restart()  # not taken over: no window
    assert watch.measure(now + 2 * WINDOW, count) is None
    watch.restart(now + 3 * WINDOW, count)  # asked again: a window from then
    assert watch.measure(now + 4 * WINDOW, count + 40) is Verdict.BACK


async def _position_rate(link: MavlinkLink, arrivals: int, timeout: float) -> float:
    """GLOBAL_POSITION_INT's rate (Hz) over the next `arrivals` of it on link."""
    times: list[float] = []
    done = asyncio.Event()

    def arrived(_msg: object) -> None:
        times.append(time.monotonic())
        if len(times) == arrivals:
            done.set()

    link.subscribe("GLOBAL_POSITION_INT", arrived)
    await asyncio.wait_for(done.wait(), timeout)
    return (arrivals - 1) / (times[arrivals - 1] - times[0])


async def _second_ground_station() -> tuple[StatusEvent, float, list[StatusEvent]]:
    """The agent on the ground, then a second client asking for every stream at 4 Hz; the
    agent's event about it, the rate then measured on the second client (about 3 s of it),
    and the agent's events until then."""
    stop = asyncio.Event()
    async with (
        emulated("ardupilot", 1, SCENARIO) as (_, urls),
        ground_and_agent_buses() as (gcs, agent_bus),
        asyncio.TaskGroup() as tasks,
    ):
        events = watch(gcs, MISSION, 1, "status", StatusEvent)
        config = agent_config(1, urls[0], MISSION, SCENARIO, rate=RATE, launch="on-request")
        tasks.create_task(Agent(config, agent_bus).run(stop))
        try:
            async with asyncio.timeout(60), MavlinkLink(LinkConfig(urls[0], 255, 190)) as other:
                seen = [await events.get()]
                while seen[-1].status != "ready":
                    seen.append(await events.get())
                heartbeat = await other.wait_autopilot(10.0)
                assert heartbeat is not None
                assert await _position_rate(other, 2 * round(RATE), 10.0) > 0.8 * RATE
                other.send(
                    other.mav.request_data_stream_encode(
                        heartbeat.get_srcSystem(),
                        mavlink.MAV_COMP_ID_AUTOPILOT1,
                        mavlink.MAV_DATA_STREAM_ALL,
                        4,
                        1,
                    )
                )
                while not STARVED_AT.fullmatch((said := await events.get()).detail):
                    seen.append(said)
                rate = await _position_rate(other, 3 * round(RATE) + 1, 10.0)
                while not events.empty():
                    seen.append(events.get_nowait())
                return said, rate, seen
        finally:
            stop.set()


def test_a_second_ground_station_does_not_starve_the_agent(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The agent notices GLOBAL_POSITION_INT at about 4 Hz within a few windows, asks for
    its 20 Hz again and gets it; it says so once (status event and log), and says in its
    log when the rate is back."""
    caplog.set_level(logging.INFO, logger="vehicle_link.agent")
    said, rate, seen = asyncio.run(_second_ground_station())
    match = STARVED_AT.fullmatch(said.detail)
    assert match is not None and float(match.group(1)) < 0.5 * RATE, said
    assert rate > 0.8 * RATE, rate
    assert not [e for e in seen if "GLOBAL_POSITION_INT" in e.detail], seen  # no flapping
    logged = [r.getMessage() for r in caplog.records]
    assert sum(bool(STARVED_AT.search(m)) for m in logged) == 1, logged
    assert any(re.search(r"GLOBAL_POSITION_INT at \S+ Hz, wanted 20 again", m) for m in logged)
