"""Operator actions over real Zenoh peers: `swarm action` as a separate process publishes
the request, the test plays the agents (it receives the request and answers with status
events, in the words of vehicle_link.action_decisions), and the exit status says whether
every addressed agent told a good outcome; the live view's keys publish the same request.
No agent code is involved."""

from __future__ import annotations

import asyncio
import os
import pty
import subprocess
import sys
from collections.abc import Iterable

import pytest

from gcs.live_view import LiveView
from gcs.station import GroundStation, StationConfig
from tests.netutil import zenoh_endpoint
from tests.procs import finished
from vehicle_link.bus import keys
from vehicle_link.bus.schema import ActionRequest, StatusEvent, bus_clock
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(90)
MISSION = "paper-1"  # 4 vehicles, ids 1..4


async def _swarm(*args: str, stdin: int = subprocess.DEVNULL) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", *args,
        stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip


async def _finish(proc: asyncio.subprocess.Process) -> tuple[int, str, str]:
    return await finished(proc, 40)


async def _action(
    args: list[str], answer: Iterable[tuple[int, str]], present: tuple[int, ...] = ()
) -> tuple[ActionRequest, int, str, str]:
    """Run `swarm action ARGS --yes` against test agents that answer, in turn, with the
    (id, detail) pairs of `answer`; returns the request received and the process's result."""
    endpoint = zenoh_endpoint()
    requests: asyncio.Queue[ActionRequest] = asyncio.Queue()
    async with Bus(BusConfig(listen=(endpoint,))) as agents:
        agents.subscribe(keys.action(MISSION), ActionRequest, lambda _k, r: requests.put_nowait(r))
        for vid in present:
            agents.declare_presence(keys.vehicle_presence(MISSION, vid))
        proc = await _swarm(
            "action", *args, "--mission", MISSION, "--yes", "--zenoh-connect", endpoint
        )
        try:
            async with asyncio.timeout(30):
                request = await requests.get()
            for seq, (vid, detail) in enumerate(answer):
                key = keys.vehicle(MISSION, vid, "status")
                assert await agents.wait_matching(key, 10.0)
                event = StatusEvent(id=vid, t=bus_clock(), seq=seq, status="holding", detail=detail)
                agents.publish(key, event)
        finally:
            rc, out, err = await _finish(proc)
    return request, rc, out, err


def test_action_for_listed_vehicles_is_published_and_answered() -> None:
    before = bus_clock()
    request, rc, out, err = asyncio.run(
        _action(
            ["land", "--id", "3", "--id", "2", "--wait", "10"],
            {2: "land: MAV_RESULT 0", 3: "land: MAV_RESULT 0"}.items(),
        )
    )
    assert (request.action, request.vehicles, request.origin) == ("land", (2, 3), "swarm action")
    assert request.seq == 1 and before <= request.t <= bus_clock()
    assert rc == 0, err
    assert "sent land to vehicles 2, 3" in out
    assert "vehicle 2: holding (land: MAV_RESULT 0)" in out
    assert "vehicle 3: holding (land: MAV_RESULT 0)" in out


def test_action_for_all_fails_when_an_agent_does_not_answer() -> None:
    # all = the scenario's 1..4 plus vehicle 7, present on the bus; 4 says something else
    request, rc, out, err = asyncio.run(
        _action(
            ["hold", "--wait", "3"],
            {
                1: "hold: MAV_RESULT 0",
                2: "hold",
                3: "hold: ok",
                7: "hold: ok",
                4: "holding",
            }.items(),
            present=(7,),
        )
    )
    assert (request.action, request.vehicles) == ("hold", ())
    assert rc == 1
    assert "sent hold to every vehicle of mission paper-1" in out
    assert "vehicle 7: holding (hold: ok)" in out
    assert "vehicle 4: holding (holding)" in out  # shown, but it is no answer
    assert "no answer to hold from vehicle 4 in 3 s" in err


ARMING = "arm-takeoff from swarm action: arming"


def test_arm_takeoff_waits_for_the_climb_and_fails_on_a_refusal() -> None:
    # 1 arms and climbs; 2 arms, then its autopilot refuses; "arming" is no outcome yet
    refused = "arm-takeoff from swarm action: arming refused, MAV_RESULT_DENIED"
    request, rc, out, err = asyncio.run(
        _action(
            ["arm-takeoff", "--id", "1", "--id", "2", "--timeout", "20"],
            [
                (1, ARMING),
                (2, ARMING),
                (1, "arm-takeoff from swarm action: launched, MAV_RESULT_ACCEPTED"),
                (2, refused),
            ],
        )
    )
    assert (request.action, request.vehicles) == ("arm-takeoff", (1, 2))
    assert rc == 1
    assert "vehicle 1: arm-takeoff done: launched, MAV_RESULT_ACCEPTED" in out
    assert "swarm: vehicle 2: arm-takeoff failed: arming refused, MAV_RESULT_DENIED" in err


def test_arm_takeoff_that_only_arms_times_out() -> None:
    _, rc, out, err = asyncio.run(
        _action(["arm-takeoff", "--id", "3", "--timeout", "2"], [(3, ARMING)])
    )
    assert rc == 1 and f"vehicle 3: holding ({ARMING})" in out  # shown, but no outcome
    assert "swarm: vehicle 3: arm-takeoff no outcome in 2 s" in err


def test_a_refused_action_exits_non_zero_with_the_reason() -> None:
    refusal = "land from swarm action: refused, on the ground"
    _, rc, out, err = asyncio.run(
        _action(["land", "--id", "2", "--id", "4"], [(2, "land from swarm action: land "
                "MAV_RESULT_ACCEPTED"), (4, refusal)])
    )  # fmt: skip
    assert rc == 1
    assert "vehicle 2: land done: land MAV_RESULT_ACCEPTED" in out
    assert "swarm: vehicle 4: land failed: refused, on the ground" in err


def test_action_refuses_without_terminal_or_yes() -> None:
    async def run() -> tuple[int, str, str]:
        endpoint = zenoh_endpoint()
        return await _finish(
            await _swarm("action", "rtl", "--mission", MISSION, "--zenoh-connect", endpoint)
        )

    rc, out, err = asyncio.run(run())
    assert rc == 2 and out == ""
    assert err.strip() == (
        "swarm: error: rtl changes how aircraft move: confirm it on a terminal, or pass --yes"
    )


def test_action_asks_on_a_terminal_and_sends_nothing_unless_confirmed() -> None:
    async def run() -> tuple[int, str, str]:
        master, slave = pty.openpty()
        try:
            proc = await _swarm("action", "land", "--mission", MISSION, stdin=slave)
            os.write(master, b"n\n")
            return await _finish(proc)
        finally:
            os.close(master)
            os.close(slave)

    rc, out, err = asyncio.run(run())
    assert "land all 4 vehicles of mission paper-1? [y/N]" in out
    assert rc == 1 and "not confirmed: nothing sent" in err


def test_live_view_keys_publish_the_action_after_confirmation() -> None:
    async def run() -> list[ActionRequest]:
        endpoint = zenoh_endpoint()
        received: asyncio.Queue[ActionRequest] = asyncio.Queue()
        async with (
            Bus(BusConfig(listen=(endpoint,))) as gcs_bus,
            Bus(BusConfig(connect=(endpoint,))) as agents,
        ):
            agents.subscribe(
                keys.action(MISSION), ActionRequest, lambda _k, r: received.put_nowait(r)
            )
            station = GroundStation(StationConfig(scenario=load_scenario(MISSION)), gcs_bus)
            view = LiveView(station, asyncio.Event())
            assert await gcs_bus.wait_matching(keys.action(MISSION), 10.0)
            for key in "ln" + "ry":  # land, cancelled; rtl, confirmed
                view.press(key)
            assert view.prompt.message == "sent rtl (request 1)"
            async with asyncio.timeout(10):
                return [await received.get()]

    [request] = asyncio.run(run())
    assert (request.action, request.vehicles, request.origin) == ("rtl", (), "swarm gcs")
