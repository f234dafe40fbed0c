"""Web console load: the ground station's CPU while it serves its page, against the same
station without `--web`, measured in the same run (issue #16).

Run: `.venv/bin/python -m bench.web_console [N]` (default 20 vehicles; about 3 min).

First the cost of one frame (built from a snapshot of N vehicles and encoded), in this
process. Then `swarm gcs --mission paper-1 --headless` runs as its own process, fed over
real Zenoh by bench.gcs_load's driver (N vehicles: presence, states at 20 Hz, observations
at 10 Hz), in three rounds, twice in turn, each a fresh ground station: without --web (the
baseline); with --web and one reader of its event stream in this process (what serving
costs the station); with --web and its page open in the system's headless chromium (what
an operator does; here the browser shares the station's 2 cores). bench.gcs_load measures
the station over a WINDOW s window after every vehicle is a member: its CPU (all threads,
% of one core), formation commands per second and resident memory; the client, connected
from before the vehicles join to the end of that window, counts the frames it got over
that span (the page: its own counter, `window.swarmConsole.stats`), and the browser's
processes' CPU is taken over the same span (an operator's browser usually runs on
another machine). Needs `make browser` (Debian's chromium).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import sys
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path

import aiohttp
import numpy as np
from playwright.async_api import async_playwright

from bench.common import Children, CpuWindow, machine_line
from bench.gcs_load import SCENARIO, WINDOW, drive_station
from estimator import Estimate, TrackStatus
from gcs.station import StationSnapshot
from gcs.web.frames import frame
from gcs.web.server import UPDATE_HZ, encode_json
from vehicle_link.bus.schema import VehicleState, bus_clock
from vehicle_link.loopback import free_port, zenoh_endpoint

N_VEHICLES = 20
CHROMIUM = "/usr/bin/chromium"
ROUNDS = ("without --web", "--web, one stream", "--web, one page")
REPEATS = 2
FRAMES = "() => window.swarmConsole.stats.frames"


@dataclass(frozen=True)
class Round:
    cpu: float  # % of one core
    commands: float  # per s
    mib: float
    client_hz: float | None  # frames per s the client counted
    browser_cpu: float | None  # % of one core, all its processes


def _browser_pids() -> list[int]:
    """The chromium processes this process started (through Playwright's driver)."""
    parents: dict[int, int] = {}
    names: dict[int, str] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            head, tail = stat.read_text().rsplit(")", 1)
            pid = int(stat.parent.name)
            parents[pid], names[pid] = int(tail.split()[1]), head.split("(", 1)[1]

    def ours(pid: int) -> bool:
        while pid > 1:
            pid = parents.get(pid, 0)
            if pid == os.getpid():
                return True
        return False

    return [pid for pid, name in names.items() if "chrom" in name and ours(pid)]


Counter = Callable[[], Awaitable[int]]


async def _no_frames() -> int:
    return 0


@contextlib.asynccontextmanager
async def _stream(url: str) -> AsyncIterator[Counter]:
    """One client of the event stream in this process, counting the frames it reads."""
    count = 0

    async def read() -> None:
        nonlocal count
        async with aiohttp.ClientSession() as http, http.get(url + "api/stream") as response:
            async for line in response.content:
                count += line.startswith(b"event: frame")

    async def frames() -> int:
        return count

    task = asyncio.create_task(read())
    try:
        yield frames
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


@contextlib.asynccontextmanager
async def _page(url: str) -> AsyncIterator[Counter]:
    """The console's page in headless chromium, counting frames with its own counter."""
    async with async_playwright() as playwright:
        browser = await playwright.chromium.launch(executable_path=CHROMIUM)
        try:
            page = await browser.new_page(viewport={"width": 1600, "height": 1000})
            await page.goto(url)
            await page.wait_for_function(f"{FRAMES} > 0", timeout=30_000)

            async def frames() -> int:
                return int(await page.evaluate(FRAMES))

            yield frames
        finally:
            await browser.close()


@contextlib.asynccontextmanager
async def _client(name: str, url: str) -> AsyncIterator[Counter]:
    """The round's client of the web console: none, one stream reader, or one page."""
    if name == ROUNDS[1]:
        async with _stream(url) as frames:
            yield frames
    elif name == ROUNDS[2]:
        async with _page(url) as frames:
            yield frames
    else:
        yield _no_frames


async def _round(endpoint: str, n: int, pid: int, kids: Children, name: str, url: str) -> Round:
    """bench.gcs_load's measurement of the station, with the round's client connected from
    before the vehicles join to the end of the window (its frames and CPU over that span)."""
    async with _client(name, url) as frames:
        browser = _browser_pids() if name == ROUNDS[2] else []
        cpu = CpuWindow(browser)
        cpu.start()
        frames0, t0 = await frames(), time.monotonic()
        station = await drive_station(endpoint, n, pid, kids, together=True)
        frames1, wall = await frames(), time.monotonic() - t0
        return Round(
            cpu=station.gcs_cpu,
            commands=station.commands,
            mib=station.gcs_mib,
            client_hz=(frames1 - frames0) / wall if name != ROUNDS[0] else None,
            browser_cpu=sum(cpu.percent().values()) if browser else None,
        )


def measure(n: int, name: str) -> Round:
    endpoint = zenoh_endpoint()
    args = ["gcs", "--mission", SCENARIO.name, "--headless", "--zenoh-listen", endpoint]
    port = free_port()
    if name != ROUNDS[0]:
        args += ["--web", f"127.0.0.1:{port}"]
    with Children() as kids:
        gcs = kids.start("gcs", "gcs.cli", *args)
        if name != ROUNDS[0] and not gcs.wait_log("web console on", 30.0):
            raise RuntimeError(f"the web console did not start:\n{gcs.tail()}")
        url = f"http://127.0.0.1:{port}/"
        return asyncio.run(_round(endpoint, n, gcs.proc.pid, kids, name, url))


def frame_cost(n: int, repeats: int = 300) -> float:
    """Median s to build and encode one frame of n vehicles (what the server does per tick)."""
    t = bus_clock()
    states = tuple(
        VehicleState(id=i + 1, t=t - 0.02, seq=1, p=(float(i), 2.0, 10.0), v=(0.5, 0.1, 0.0),
                     autopilot="ardupilot", mode="GUIDED", armed=True, status="flying",
                     battery=0.9)
        for i in range(n)
    )  # fmt: skip
    estimate = Estimate(
        t, np.array([5.0, 5.0, 0.1, 0.0]), np.eye(4) * 0.1, TrackStatus.CONFIRMED, t
    )
    snap = StationSnapshot(
        t=t, mission=SCENARIO.name, states=states, present=frozenset(range(1, n + 1)),
        members=tuple(range(1, n + 1)), leader=None, centre=(5.0, 5.0, 10.0), r_a=2.0,
        r_d=1.5, estimate=estimate, guidance="tracking", search_radius=None,
        commands_sent=100, command_rate=10.0, rate=10.0, drops=(), events=(),
    )  # fmt: skip
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        encode_json(frame(snap, SCENARIO.origin))
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else N_VEHICLES
    if not os.path.exists(CHROMIUM):
        sys.exit(f"{CHROMIUM} is missing: `make browser` installs it")
    print(f"machine: {machine_line()}")
    cost = frame_cost(n)
    print(
        f"one frame of {n} vehicles built and encoded: {cost * 1e6:.0f} µs (median), i.e. "
        f"{cost * UPDATE_HZ * 100:.1f} % of a core at {UPDATE_HZ:g} frames/s"
    )
    print(
        f"swarm gcs --headless in its own process, {n} vehicles on the bus (bench.gcs_load's "
        f"driver); {WINDOW:g} s window per round, the rounds twice in turn; the page in "
        "headless chromium"
    )
    print(f"{'round':>17} {'gcs CPU %':>9} {'x baseline':>10} {'commands/s':>10} "
          f"{'ms/command':>10} {'gcs MiB':>8} {'client frames/s':>15} "
          f"{'browser CPU %':>13}")  # fmt: skip
    cpu: dict[str, list[float]] = {name: [] for name in ROUNDS}
    for name in ROUNDS * REPEATS:
        r = measure(n, name)
        cpu[name].append(r.cpu)
        base = float(np.median(cpu[ROUNDS[0]]))
        client = "-" if r.client_hz is None else f"{r.client_hz:.1f}"
        browser = "-" if r.browser_cpu is None else f"{r.browser_cpu:.1f}"
        print(f"{name:>17} {r.cpu:9.1f} {r.cpu / base:10.2f} {r.commands:10.1f} "
              f"{r.cpu * 10 / r.commands:10.2f} {r.mib:8.1f} {client:>15} "
              f"{browser:>13}")  # fmt: skip
    base = float(np.median(cpu[ROUNDS[0]]))
    medians = ", ".join(f"{name} {np.median(v):.1f} %" for name, v in cpu.items())
    ratios = ", ".join(f"x{np.median(cpu[name]) / base:.2f} {name}" for name in ROUNDS[1:])
    print(f"gcs CPU medians: {medians} ({ratios})")
    print(
        "CPU % of one core; gcs: the station's process; one stream: a reader of the event "
        "stream in the driver's process (the server's cost alone); one page: the console in "
        "chromium (it shares this machine's cores here); browser: every chromium "
        "process; client frames/s: counted by the stream reader, or by the page itself; "
        "ms/command: the station's CPU per formation command (it steps on every observation, "
        "so its commands/s follows what it received: a starved station steps less)"
    )


if __name__ == "__main__":
    main()
