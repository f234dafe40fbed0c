"""Operator actions over real Zenoh peers: `swarm action` as a separate process publishes
the request, the test plays the agents (it receives the request and answers with status
events), and the exit status says whether every addressed agent answered; the live view's
keys publish the same request. No agent code is involved."""

from __future__ import annotations

import asyncio
import os
import pty
import subprocess
import sys

import pytest

from gcs.live_view import LiveView
from gcs.station import GroundStation, StationConfig
from tests.netutil import zenoh_endpoint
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
    try:
        async with asyncio.timeout(40):
            out, err = await proc.communicate()
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    assert proc.returncode is not None
    return proc.returncode, out.decode(), err.decode()


async def _action(
    args: list[str], answer: dict[int, str], present: tuple[int, ...] = ()
) -> tuple[ActionRequest, int, str, str]:
    """Run `swarm action ARGS --yes` against test agents that answer with
    answer[id] as the detail; returns the request received and the process's result."""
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
            for seq, (vid, detail) in enumerate(answer.items()):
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
            {2: "land: MAV_RESULT 0", 3: "land: MAV_RESULT 0"},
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
            {1: "hold: MAV_RESULT 0", 2: "hold", 3: "hold: ok", 7: "hold: ok", 4: "holding"},
            present=(7,),
        )
    )
    assert (request.action, request.vehicles) == ("hold", ())
    assert rc == 1
    assert "sent hold to every vehicle of mission paper-1" in out
    assert "vehicle 7: holding (hold: ok)" in out
    assert "vehicle 4: holding (holding)" in out  # shown, but it is no answer
    assert "no answer to hold from vehicle 4 in 3 s" in err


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
            assert view.prompt.message == "sent rtl to all (request 1)"
            async with asyncio.timeout(10):
                return [await received.get()]

    [request] = asyncio.run(run())
    assert (request.action, request.vehicles, request.origin) == ("rtl", (), "swarm gcs")
