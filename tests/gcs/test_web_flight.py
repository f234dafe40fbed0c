"""The web console's page in a real headless browser during a real flight: `swarm up
paper-4 --web PORT --web-control` (emulator, agents and ground station on loopback, an
obstacle on the way to the target), 40 s in formation. Every vehicle the page draws is the
state with that id and time stamp in the flight's own bus log, drawn there on the page's
grid; the table lists the four members flying; the page's own frame counter says it
updated at 10 Hz or more through the flight, with no second without a frame. The
screenshot (past the obstacle, the target's estimate drawn) goes to the test's folder and,
with WEB_CONSOLE_SCREENSHOT=PATH (`make docs-screenshot`), there too. Then vehicle 2,
picked in the table, is held from the page (asked, confirmed): its agent answers, the page
shows the outcome and the vehicle holding, and the others fly on; then landed from the
page, until its autopilot's message that it landed and disarmed shows in the events.
"""

from __future__ import annotations

import asyncio
import os
import re
import shutil
from pathlib import Path

import pytest
from playwright.async_api import Page

from gcs.flight import read_flight
from tests.gcs.test_web_browser import browser_page, check_drawn, next_frames, read_page
from tests.netutil import free_port
from tests.procs import Child, swarm

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
SCENARIO = "paper-4"
#: s in formation: the centre passes the obstacle, the cameras find the target (about 25 s),
#: then vehicle 2 is held and landed (about 20 s from 10 m)
FLOWN = 55
SAMPLES = 40
PAGE_RATE = 10.0  # Hz the page must receive at least


async def _watch(url: str, shot: Path) -> tuple[list[dict], dict]:  # type: ignore[type-arg]
    """The page's states sampled through the flight, and its state at the screenshot."""
    async with browser_page(url) as page:
        members = (
            "() => { const f = window.swarmConsole.frame; return f && f.vehicles.length == 4"
            " && f.vehicles.every((v) => v.role == 'member' && v.status == 'flying'); }"
        )
        await page.wait_for_function(members, timeout=120_000)
        samples = []
        for _ in range(SAMPLES):
            state = await read_page(page)
            samples.append(state)
            await next_frames(page, state["frames"], 3)
        # the picture: past the obstacle, the cameras on the target (its estimate drawn)
        tracking = "() => { const f = window.swarmConsole.frame; return f.centre[0] > 20"
        await page.wait_for_function(
            f"{tracking} && f.estimate && f.estimate.usable; }}", timeout=90_000
        )
        await page.mouse.move(700, 300)
        final = await read_page(page)
        await page.screenshot(path=str(shot))
        await _hold_vehicle_2(page, shot.with_name("held.png"))
    return samples, final


async def _ask_and_confirm(page: Page, action: str) -> None:
    """Press the action's button for the selected vehicle 2, read the question, confirm."""
    await page.click(f'#actions button[data-action="{action}"]')
    asked = await page.text_content("#question span")
    assert asked == f"{action} vehicle 2 of mission {SCENARIO}?", asked
    await page.click("#confirm")


async def _hold_vehicle_2(page: Page, shot: Path) -> None:
    """Pick vehicle 2 in the table, hold it from the page, and see it held."""
    assert await page.text_content("#control-badge") == "control"
    await page.click('#vehicles tbody tr[data-id="2"]')
    assert await page.text_content("#selection") == "for vehicle 2"
    await _ask_and_confirm(page, "hold")
    told = (
        "() => { const a = (window.swarmConsole.frame.actions || []).at(-1);"
        " return a && a.outcomes['2'] !== undefined; }"
    )
    await page.wait_for_function(told, timeout=30_000)
    holding = "() => window.swarmConsole.frame.vehicles.find((v) => v.id == 2).status == 'holding'"
    await page.wait_for_function(holding, timeout=30_000)
    frame = await page.evaluate("() => window.swarmConsole.frame")
    (action,) = frame["actions"]
    assert (action["action"], action["vehicles"], action["origin"]) == ("hold", [2], "web console")
    assert action["outcomes"]["2"]["done"], action
    assert await page.text_content("#outcomes li") == f"#{action['seq']} hold vehicle 2: done"
    others = {v["id"]: v["status"] for v in frame["vehicles"] if v["id"] != 2}
    assert others == {1: "flying", 3: "flying", 4: "flying"}, others
    await page.screenshot(path=str(shot))
    await _ask_and_confirm(page, "land")  # vehicle 2 still selected
    landed = (
        "() => window.swarmConsole.events.heard.some((e) => e.id == 2"
        " && e.detail == 'autopilot INFO: Landed, disarmed')"
    )
    await page.wait_for_function(landed, timeout=60_000)
    assert await page.text_content("#outcomes li") == f"#{action['seq'] + 1} land vehicle 2: done"


def test_the_page_follows_a_real_flight(tmp_path: Path) -> None:
    port = free_port()
    up = Child(swarm("up", SCENARIO, "--duration", str(FLOWN), "--web", str(port),
                     "--web-control", "--out", str(tmp_path), "--allow-degraded"))  # fmt: skip
    try:
        line = up.wait_for_match(r"web console on http://\S+", 120, stream="stderr")
        url = line.split("web console on ", 1)[1].split()[0]
        assert re.fullmatch(rf"http://127\.0\.0\.1:{port}/#key=[\w-]{{32}}", url), line
        samples, final = asyncio.run(_watch(url, tmp_path / "flight.png"))
        assert up.popen.wait(timeout=120) == 0, up.tail()
    finally:
        up.stop()
        up.reap()

    (folder,) = (p for p in tmp_path.iterdir() if p.is_dir())
    flight = read_flight(folder)
    heard = {(s.id, s.t): s.p for states in flight.states.values() for s in states}
    assert sum(check_drawn(state, heard) for state in samples) == 4 * SAMPLES
    for state in samples:
        rows = {row["id"]: row for row in state["rows"]}
        assert sorted(rows) == [1, 2, 3, 4]
        assert all((r["role"], r["status"]) == ("member", "flying") for r in rows.values())
    held = [e for e in flight.events if e.detail.startswith("hold from web console")]
    assert [(e.id, e.detail) for e in held] == [(2, "hold from web console: accepted")], held
    assert any(s.status == "holding" for s in flight.states[2])
    assert not any(s.status == "holding" for vid in (1, 3, 4) for s in flight.states[vid])
    assert flight.states[2][-1].status == "landed" and not flight.states[2][-1].armed
    key = url.split("#key=")[1]  # said to the operator only, never logged
    assert not any(key in p.read_text(errors="replace") for p in folder.rglob("*") if p.is_file())
    xs = [v["p"][0] for v in samples[-1]["vehicles"]]
    assert min(xs) > max(v["p"][0] for v in samples[0]["vehicles"])  # they moved on
    # the page's own counter, over the whole flight it saw
    assert final["mean"] >= PAGE_RATE, final["mean"]
    assert min(final["perSecond"][1:-1]) > 0, final["perSecond"]  # never stalled a second
    assert (tmp_path / "flight.png").stat().st_size > 50_000
    docs = os.environ.get("WEB_CONSOLE_SCREENSHOT")
    if docs:
        shutil.copyfile(tmp_path / "flight.png", docs)
