"""Replay in the web console: a flight folder written by the ground station's own recorder
(two vehicles flying east for 10 s, formation commands, estimates, status events, a bad
payload) gives, at any bus time, the frame the live station would have drawn; `swarm
replay FOLDER --web PORT` plays it in the page: the slider seeks, play advances, and the
vehicles are drawn where the log has them at the page's time."""

from __future__ import annotations

import asyncio
from bisect import bisect_right
from pathlib import Path

import aiohttp
import pytest

from gcs.recording import BusRecorder, start_flight_folder
from gcs.web.replay import NOT_LOGGED, FlightSource
from tests.gcs.test_web_browser import browser_page, check_drawn, read_page
from tests.netutil import free_port
from tests.procs import processes, swarm
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    FormationCommand,
    StatusEvent,
    TargetEstimate,
    VehicleState,
    bus_clock,
    encode,
)

pytestmark = pytest.mark.timeout(120)
MISSION = "paper-1"
STEPS, DT = 200, 0.05  # 10 s of states at 20 Hz
PLAYING = "() => window.swarmConsole.replay.playing"


def _p(vid: int, k: int) -> tuple[float, float, float]:
    return (0.1 * k, float(vid), 10.0)


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    """The folder and its first state's time t0 (its presence and the bad payload are
    logged before t0)."""
    folder = tmp_path_factory.mktemp("flight")
    start_flight_folder(folder, MISSION)
    recorder = BusRecorder(folder, MISSION)
    for vid in (1, 2):
        recorder.on_presence(keys.vehicle_presence(MISSION, vid), True)
    recorder.on_payload(keys.vehicle(MISSION, 2, "state"), b"junk")
    t0 = bus_clock() + 1.0

    def send(key: str, message: object) -> None:
        recorder.on_payload(key, encode(message))  # type: ignore[arg-type]

    for k in range(STEPS):
        t = t0 + k * DT
        for vid in (1, 2):
            status = "flying" if k >= 40 else "staging"
            state = VehicleState(id=vid, t=t, seq=k + 1, p=_p(vid, k), v=(2.0, 0.0, 0.0),
                                 autopilot="ardupilot", mode="GUIDED", armed=True,
                                 status=status, battery=0.75)  # fmt: skip
            send(keys.vehicle(MISSION, vid, "state"), state)
            if k in (0, 40):
                event = StatusEvent(id=vid, t=t, seq=k + 1, status=status, detail=f"at {k}")
                send(keys.vehicle(MISSION, vid, "status"), event)
        if k % 2 == 0:
            members = (1, 2) if k >= 40 else ()
            send(keys.formation_command(MISSION),
                 FormationCommand(t=t, seq=k, centre=(0.1 * k, 1.5, 10.0), v_c=(2.0, 0, 0),
                                  a_c=(0.0, 0, 0), members=members, r_a=2.0, k_s=5.0, k_r=5.0,
                                  saturation=3.0))  # fmt: skip
            send(keys.target_estimate(MISSION),
                 TargetEstimate(t=t, seq=k, x=(5.0, 5.0, 0.0, 0.0),
                                cov=(4.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1),
                                status="confirmed"))  # fmt: skip
    recorder.close()
    return folder, t0


def test_a_replayed_frame_is_what_the_station_had_then(flight: tuple[Path, float]) -> None:
    folder, t0 = flight
    source = FlightSource(folder, 20.0)
    assert (source.start, source.end) == (t0, t0 + (STEPS - 1) * DT)
    at = t0 + 60 * DT + 0.01  # just after the 61st state
    record = source.frame(at)
    assert record["t"] == at
    vehicles = {v["id"]: v for v in record["vehicles"]}
    for vid in (1, 2):
        v = vehicles[vid]
        assert (v["t"], v["p"]) == (t0 + 60 * DT, list(_p(vid, 60)))
        assert (v["role"], v["status"], v["battery"]) == ("member", "flying", 0.75)
        assert v["link_age"] == pytest.approx(0.01, abs=1e-3)
    assert record["members"] == [1, 2] and record["centre"] == [6.0, 1.5, 10.0]
    assert record["estimate"]["ellipse"] == [2.0, 1.0, 0.0]
    assert record["commands_sent"] == 31 and record["command_rate"] == pytest.approx(10.0)
    assert record["drops_total"] == 1 and record["guidance"] == NOT_LOGGED
    assert [e["detail"] for e in record["events"]] == ["at 0", "at 0", "at 40", "at 40"]
    early = source.frame(t0 + 10 * DT)
    assert early["members"] == [] and {v["status"] for v in early["vehicles"]} == {"staging"}
    assert source.frame(t0 - 100.0)["t"] == t0 and source.frame(None)["t"] == t0  # clamped
    assert source.frame(t0 + 1e6)["t"] == source.end
    layout = source.layout()
    assert layout["replay"] == {"start": t0, "end": source.end, "folder": folder.name}


async def _page(url: str, t0: float, shot: Path) -> None:
    async with aiohttp.ClientSession() as http:
        for bad in ("nan", "abc", "inf"):
            async with http.get(f"{url}api/frame?t={bad}") as response:
                assert response.status == 400 and "t: must be a bus time" in await response.text()
    heard = {(vid, t0 + k * DT): _p(vid, k) for vid in (1, 2) for k in range(STEPS)}
    async with browser_page(url) as page:
        assert await page.is_visible("#replay")
        seek = "(s) => { s.value = '3'; s.dispatchEvent(new Event('input')); }"
        await page.locator("#slider").evaluate(seek)
        await page.wait_for_function(f"() => window.swarmConsole.frame.t == {t0 + 3.0}")
        state = await read_page(page)
        assert check_drawn(state, heard) == 2
        assert {v["t"] for v in state["vehicles"]} == {t0 + 60 * DT}  # the state at 3 s
        await page.select_option("#speed", "4")
        await page.click("#play")
        times = sorted({t for _, t in heard})
        end = t0 + (STEPS - 1) * DT
        seen: set[float] = set()
        while not seen or state["t"] < end:  # played: each frame is the log's latest state
            if not await page.evaluate(PLAYING):  # it stops at the end: its last frame
                await page.wait_for_function(f"() => window.swarmConsole.frame.t == {end}")
            state = await read_page(page)
            latest = times[bisect_right(times, state["t"]) - 1]
            assert {v["t"] for v in state["vehicles"]} == {latest}
            assert check_drawn(state, heard) == 2
            seen.add(state["t"])
            await page.wait_for_function(
                f"() => window.swarmConsole.stats.frames > {state['frames']} || !({PLAYING})()"
            )
        assert len(seen) >= 3
        assert await page.text_content("#play") == "play"
        await page.screenshot(path=str(shot))


def test_swarm_replay_web_plays_the_flight_in_the_page(
    flight: tuple[Path, float], tmp_path: Path
) -> None:
    folder, t0 = flight
    port = free_port()
    with processes(swarm("replay", str(folder), "--web", f"127.0.0.1:{port}")) as (replay,):
        replay.wait_for_match(rf"on http://127\.0\.0\.1:{port}/", 60)
        asyncio.run(_page(f"http://127.0.0.1:{port}/", t0, tmp_path / "replay.png"))
    assert (tmp_path / "replay.png").stat().st_size > 20_000


def test_a_folder_that_is_no_flight_is_one_line(tmp_path: Path) -> None:
    import subprocess

    result = subprocess.run(swarm("replay", str(tmp_path), "--web", "0"), capture_output=True,
                            text=True, timeout=60, check=False)  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"swarm: error: {tmp_path}: not a flight folder (no bus.jsonl)"
    ]
