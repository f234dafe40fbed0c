"""The web console's page in a real headless browser (the system's chromium, driven by
Playwright) on `swarm gcs --web`, fed over real Zenoh by a test publisher playing two
agents: each vehicle is drawn where the state the agent published puts it (read back
through the page's own grid lines), the table lists them, the cursor's lat/lon is the
mission origin's plane, a click on a row selects the vehicle on the map, an autopilot's
message shows in the events, and a vehicle whose link is cut raises the station's alarm on
the page. Also the helpers
the flight test (test_web_flight.py) shares: the browser, reading the page, the check of a
drawn position against the grid."""

from __future__ import annotations

import asyncio
import contextlib
import re
from collections.abc import AsyncIterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import pymap3d
import pytest
from playwright.async_api import Page, async_playwright

from tests.gcs.test_web_server import MISSION, SCENARIO, _agents
from tests.netutil import free_port, zenoh_endpoint
from tests.procs import processes, swarm
from vehicle_link.bus import keys
from vehicle_link.bus.schema import StatusEvent, bus_clock
from vehicle_link.bus.zenoh_io import Bus, BusConfig

pytestmark = pytest.mark.timeout(120)
#: Debian's chromium (`make browser` installs it); Playwright never downloads a browser.
CHROMIUM = Path("/usr/bin/chromium")
VIEWPORT = {"width": 1600, "height": 1000}
WAIT_MS = 30_000  # ms allowed for any one page condition
#: The page's state, read in one go: frames counted, the grid lines, the vehicles drawn
#: (data attributes and the pixel position of their translate), the table's rows.
READ_PAGE = """() => {
  const app = window.swarmConsole;
  const plan = document.getElementById("plan");
  const lines = [...plan.querySelectorAll(".grid line[data-axis]")].map((l) => ({
    axis: l.dataset.axis, value: +l.dataset.value,
    px: +(l.dataset.axis === "x" ? l.getAttribute("x1") : l.getAttribute("y1")),
  }));
  const vehicles = [...plan.querySelectorAll("g.vehicle")].map((g) => {
    const m = /translate\\(([^ ]+) ([^)]+)\\)/.exec(g.getAttribute("transform"));
    return { id: +g.dataset.id, t: +g.dataset.t, p: [+g.dataset.x, +g.dataset.y, +g.dataset.z],
             px: [+m[1], +m[2]], status: g.dataset.status, role: g.dataset.role,
             selected: g.dataset.selected };
  });
  const rows = [...document.querySelectorAll("#vehicles tbody tr")].map((tr) => {
    const cells = [...tr.cells].map((td) => [td.dataset.col, td.textContent]);
    return Object.fromEntries([...cells, ["id", +tr.dataset.id]]);
  });
  const s = app.stats;
  return { frames: s.frames, mean: s.mean, perSecond: s.perSecond, t: app.frame && app.frame.t,
           lines, vehicles, rows, scale: app.plan.view.s };
}"""


@contextlib.asynccontextmanager
async def browser_page(url: str) -> AsyncIterator[Page]:
    """A chromium page on url with the console running (its first frame drawn); page
    errors fail the test."""
    assert CHROMIUM.exists(), f"{CHROMIUM} is missing: `make browser` installs Debian's chromium"
    errors: list[str] = []
    async with async_playwright() as playwright:
        browser = await playwright.chromium.launch(executable_path=str(CHROMIUM))
        try:
            page = await browser.new_page(viewport=VIEWPORT)  # type: ignore[arg-type]
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            await page.goto(url)
            await page.wait_for_function(
                "() => window.swarmConsole.stats.frames > 0", timeout=WAIT_MS
            )
            yield page
        finally:
            await browser.close()
    assert not errors, errors


async def read_page(page: Page) -> dict[str, Any]:
    state: dict[str, Any] = await page.evaluate(READ_PAGE)
    return state


async def next_frames(page: Page, frames: int, more: int) -> None:
    """Until the page has counted `more` frames after `frames`."""
    await page.wait_for_function(
        f"() => window.swarmConsole.stats.frames >= {frames + more}", timeout=WAIT_MS
    )


def _axis_map(lines: list[dict[str, Any]], axis: str) -> tuple[float, float]:
    """(a, b) with value = a + b * pixel, from the page's grid lines on one axis."""
    drawn = sorted((line["px"], line["value"]) for line in lines if line["axis"] == axis)
    assert len(drawn) >= 2, f"fewer than two {axis} grid lines drawn"
    (p0, v0), (p1, v1) = drawn[0], drawn[-1]
    b = (v1 - v0) / (p1 - p0)
    return v0 - b * p0, b


def drawn_position(state: dict[str, Any], vehicle: dict[str, Any]) -> tuple[float, float]:
    """Where the vehicle is drawn, in mission metres, read off the grid lines around it."""
    ax, bx = _axis_map(state["lines"], "x")
    ay, by = _axis_map(state["lines"], "y")
    return ax + bx * vehicle["px"][0], ay + by * vehicle["px"][1]


def check_drawn(state: dict[str, Any], heard: Mapping[tuple[int, float], Sequence[float]]) -> int:
    """Every vehicle on the page is the state heard on the bus with its id and time stamp,
    to the millimetre, and is drawn there (to half a pixel); how many were checked."""
    for vehicle in state["vehicles"]:
        p = heard[(vehicle["id"], vehicle["t"])]
        assert vehicle["p"] == pytest.approx(p, abs=5e-4), vehicle
        x, y = drawn_position(state, vehicle)
        pixel = 0.5 / state["scale"]
        assert (x, y) == pytest.approx(p[:2], abs=pixel + 1e-3), (vehicle, x, y)
    return len(state["vehicles"])


async def _page_of_a_station(url: str, endpoint: str, shot: Path) -> None:
    stop = asyncio.Event()
    heard: dict[tuple[int, float], tuple[float, float, float]] = {}
    silenced: set[int] = set()
    async with Bus(BusConfig(connect=(endpoint,))) as bus, browser_page(url) as page:
        agents = asyncio.create_task(_agents(bus, heard, stop, silenced))
        try:
            flying = "#vehicles tbody tr[data-status=flying]"
            await page.wait_for_function(
                f"() => document.querySelectorAll('{flying}').length == 2", timeout=WAIT_MS
            )
            checked = 0
            for _ in range(10):
                state = await read_page(page)
                checked += check_drawn(state, heard)
                await next_frames(page, state["frames"], 2)
            assert checked == 20
            rows = {row["id"]: row for row in state["rows"]}
            assert sorted(rows) == [1, 2]
            for row in rows.values():
                assert (row["mode"], row["armed"], row["battery"], row["status"]) == (
                    "OFFBOARD", "yes", "50 %", "flying",
                )  # fmt: skip
                assert re.fullmatch(r"\d+\.\d s", row["link_age"]), row
            assert (await page.text_content("#mission")) == f"mission {MISSION}"

            # the cursor over vehicle 1: its mission-frame position, and lat/lon from there
            one = next(v for v in state["vehicles"] if v["id"] == 1)
            box = await page.locator("#plan").bounding_box()
            assert box is not None
            await page.mouse.move(box["x"] + one["px"][0], box["y"] + one["px"][1])
            cursor = await page.locator("#cursor").evaluate("(e) => ({...e.dataset})")
            x, y = float(cursor["x"]), float(cursor["y"])
            assert (x, y) == pytest.approx(drawn_position(state, one), abs=1.0 / state["scale"])
            o = SCENARIO.origin
            lat, lon, _ = pymap3d.enu2geodetic(x, y, 0.0, o.lat, o.lon, o.alt)
            assert float(cursor["lat"]) == pytest.approx(lat, abs=1e-8)  # about 1 mm
            assert float(cursor["lon"]) == pytest.approx(lon, abs=1e-8)
            text = await page.text_content("#cursor")
            assert text is not None and f"{abs(lat):.6f}" in text and "N" in text

            await page.click("#vehicles tbody tr[data-id='1']")  # select vehicle 1
            await next_frames(page, state["frames"], 1)
            selected = {v["id"]: v["selected"] for v in (await read_page(page))["vehicles"]}
            assert selected == {1: "yes", 2: "no"}

            # an autopilot's message, relayed by its agent, in the events
            said = "autopilot WARNING: Preflight Fail: battery low"
            event = StatusEvent(id=1, t=bus_clock(), seq=10**6, status="flying", detail=said)
            bus.publish(keys.vehicle(MISSION, 1, "status"), event)
            await page.wait_for_function(
                f"() => document.querySelector('#events tbody').textContent.includes({said!r})",
                timeout=WAIT_MS,
            )
            # vehicle 2's link cut: the station's alarm on the page, once link_timeout passed
            assert await page.locator("#alarms").is_hidden()
            silenced.add(2)
            await page.wait_for_function(
                "() => !document.getElementById('alarms').hidden", timeout=WAIT_MS
            )
            alarm = await page.locator("#alarms span[data-key='link/2']").text_content()
            assert alarm is not None and alarm.startswith("vehicle 2 silent for"), alarm
            assert SCENARIO.alarms.link_timeout <= float(alarm.split()[4]) < 10.0
            await page.screenshot(path=str(shot))
        finally:
            stop.set()
            await agents


def test_the_page_draws_each_vehicle_where_its_agent_said(tmp_path: Path) -> None:
    endpoint, port = zenoh_endpoint(), free_port()
    gcs = swarm(
        "gcs", "--mission", MISSION, "--headless", "--zenoh-listen", endpoint,
        "--web", f"127.0.0.1:{port}",
    )  # fmt: skip
    with processes(gcs) as (station,):
        line = station.wait_for_match(r"web console on http://\S+", 60, stream="stderr")
        url = line.split("web console on ", 1)[1].split()[0]
        assert url == f"http://127.0.0.1:{port}/"
        asyncio.run(_page_of_a_station(url, endpoint, tmp_path / "station.png"))
    assert (tmp_path / "station.png").stat().st_size > 20_000
