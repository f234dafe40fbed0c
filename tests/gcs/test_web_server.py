"""The web console's server in a real ground station on real Zenoh peers (a test publisher
plays the agents): the event stream carries the layout, then frames of the states the
station heard; bad clients (garbage, a foreign Host, writes, path tricks, too many
streams) get an error and the station goes on; commands only with control, the key and
the console's own Origin, each one-line refusal naming what was wrong, and a good one
published on the bus with its outcome in the frames; the web library is loaded only with
--web; a busy or malformed --web is a one-line error."""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
import socket
import subprocess
import sys
from collections.abc import AsyncIterator
from dataclasses import dataclass

import aiohttp
import pytest

from gcs.station import GroundStation, StationConfig
from gcs.web.address import KEY_HEADER, WebAddress
from gcs.web.control import ActionDesk
from gcs.web.server import MAX_BODY, MAX_CLIENTS, SECURITY_HEADERS, StationSource, WebConsole
from tests.netutil import free_port, zenoh_endpoint
from tests.procs import swarm
from vehicle_link.bus import keys
from vehicle_link.bus.schema import ActionRequest, StatusEvent, VehicleState, bus_clock
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(90)
SCENARIO = load_scenario("paper-1")
MISSION = SCENARIO.name
WAIT = 20.0  # s allowed for any one thing the tests wait on
KEY = "k3y-of-the-test-console_0123456789"


@dataclass
class Served:
    station: GroundStation
    console: WebConsole
    url: str
    published: dict[tuple[int, float], tuple[float, float, float]]  # (id, t) -> p
    agents: Bus


async def _agents(bus: Bus, published: dict[tuple[int, float], tuple[float, float, float]],
                  stop: asyncio.Event, silenced: set[int] | None = None) -> None:  # fmt: skip
    """Vehicles 1 and 2 on the bus: presence and a flying state at 20 Hz, moving east;
    those in `silenced` (as it is at each publication) publish nothing."""
    for vid in (1, 2):
        bus.declare_presence(keys.vehicle_presence(MISSION, vid))
    seq = 0
    while not stop.is_set():
        seq += 1
        for vid in (1, 2):
            if silenced is not None and vid in silenced:
                continue
            t = bus_clock()
            p = (0.01 * seq, float(vid), 10.0)
            published[(vid, t)] = p
            bus.publish(
                keys.vehicle(MISSION, vid, "state"),
                VehicleState(id=vid, t=t, seq=seq, p=p, v=(0.2, 0.0, 0.0), autopilot="px4",
                             mode="OFFBOARD", armed=True, status="flying", battery=0.5),
            )  # fmt: skip
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), 0.05)  # the publication rate


@contextlib.asynccontextmanager
async def _served(key: str | None = None) -> AsyncIterator[Served]:
    """A station with the web console on a free loopback port (commanding with `key`, else
    view only), and two agents."""
    endpoint = zenoh_endpoint()
    stop = asyncio.Event()
    published: dict[tuple[int, float], tuple[float, float, float]] = {}
    async with (
        Bus(BusConfig(listen=(endpoint,))) as station_bus,
        Bus(BusConfig(connect=(endpoint,))) as agent_bus,
    ):
        station = GroundStation(StationConfig(scenario=SCENARIO), station_bus)
        desk = None if key is None else ActionDesk(station, key)
        console = WebConsole(
            StationSource(station, desk=desk), WebAddress("127.0.0.1", 0), desk=desk
        )
        url = await console.start()
        tasks = [
            asyncio.create_task(station.run(stop)),
            asyncio.create_task(console.run(stop)),
            asyncio.create_task(_agents(agent_bus, published, stop)),
        ]
        try:
            yield Served(station, console, url, published, agent_bus)
        finally:
            stop.set()
            await asyncio.gather(*tasks)


async def _events(response: aiohttp.ClientResponse) -> AsyncIterator[tuple[str, dict]]:  # type: ignore[type-arg]
    """(event name, data) of a server-sent event stream."""
    name, data = "message", ""
    async for raw in response.content:
        line = raw.decode().rstrip("\n")
        if line.startswith("event: "):
            name = line[7:]
        elif line.startswith("data: "):
            data += line[6:]
        elif not line and data:
            yield name, json.loads(data)
            name, data = "message", ""


async def _stream_shows_the_station() -> None:
    async with _served() as served, aiohttp.ClientSession() as http:
        async with asyncio.timeout(WAIT), http.get(served.url + "api/stream") as response:
            assert response.headers["Content-Type"] == "text/event-stream"
            assert response.headers["Content-Security-Policy"].startswith("default-src 'self'")
            events = _events(response)
            name, first = await anext(events)
            assert name == "layout" and first["mission"] == MISSION and first["view_only"]
            matched, times = 0, []
            async for name, record in events:
                assert name == "frame"
                times.append(record["t"])
                for v in record["vehicles"]:
                    if "p" in v:  # the very state the agent published, to the millimetre
                        p = served.published[(v["id"], v["t"])]
                        assert v["p"] == pytest.approx(p, abs=5e-4)
                        matched += 1
                if matched >= 20:
                    break
        assert times == sorted(times) and len(set(times)) == len(times)
        async with http.get(served.url + "api/frame") as response:
            record = await response.json()
        assert {v["id"] for v in record["vehicles"]} == {1, 2}
        assert all(v["status"] == "flying" and v["battery"] == 0.5 for v in record["vehicles"])
        async with http.get(served.url) as response:
            page = await response.text()
        assert response.status == 200 and '<script type="module" src="/static/console.js">' in page
        for name in ("console.js", "map.js", "panels.js", "svg.js", "console.css"):
            async with http.get(f"{served.url}static/{name}") as response:
                assert response.status == 200, name


def test_the_stream_sends_the_layout_then_frames_of_what_the_station_heard() -> None:
    asyncio.run(_stream_shows_the_station())


async def _raw(url: str, request: bytes) -> bytes:
    """What the server answers to raw bytes (its first KiB, or b"" if it just closes)."""
    host, port = url.split("//")[1].rstrip("/").split(":")
    reader, writer = await asyncio.open_connection(host, int(port))
    try:
        writer.write(request)
        await writer.drain()
        with contextlib.suppress(ConnectionError):
            return await asyncio.wait_for(reader.read(1024), WAIT)
        return b""
    finally:
        writer.close()
        with contextlib.suppress(ConnectionError):
            await writer.wait_closed()


async def _bad_clients() -> None:
    async with _served() as served, aiohttp.ClientSession() as http:
        url = served.url
        for request in (
            b"\x00\xff garbage \r\n\r\n",
            b"GET /" + b"a" * 20000 + b" HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
            b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: -5\r\n\r\n",
        ):
            answer = await _raw(url, request)
            assert answer == b"" or re.match(rb"HTTP/1\.[01] 4\d\d ", answer), answer[:80]
        foreign = await _raw(url, b"GET /api/frame HTTP/1.1\r\nHost: evil.example:80\r\n\r\n")
        assert re.match(rb"HTTP/1\.1 403 ", foreign), foreign[:80]  # a DNS name aimed at us
        async with http.post(url + "api/stream", data=b"{}") as response:
            assert response.status == 405  # view only: nothing is written
        for query, says in (("5", "a live ground station shows only its present"),
                            ("x", "t: must be a bus time (s), got 'x'")):  # fmt: skip
            async with http.get(f"{url}api/frame?t={query}") as response:
                assert response.status == 400 and says in await response.text()
        for path in ("static/../server.py", "static/%2e%2e/server.py", "static/", "nowhere"):
            async with http.get(url + path) as response:
                assert response.status in (403, 404), path
                assert response.headers["X-Frame-Options"] == SECURITY_HEADERS["X-Frame-Options"]
        streams = [await http.get(url + "api/stream") for _ in range(MAX_CLIENTS)]
        async with http.get(url + "api/stream") as response:
            assert response.status == 503
        for stream in streams:
            stream.close()  # the page went away mid-stream
        sent = served.station.commands_sent
        async with asyncio.timeout(WAIT):
            while served.station.commands_sent < sent + 5 or served.console.clients:
                await asyncio.sleep(0.05)  # polling the station's counters
        async with http.get(url + "api/frame") as response:
            assert response.status == 200 and (await response.json())["mission"] == MISSION


def test_bad_clients_get_an_error_and_the_station_goes_on() -> None:
    asyncio.run(_bad_clients())


async def _commands() -> None:
    async with _served(KEY) as served, aiohttp.ClientSession() as http:
        url, origin = served.url, served.url.rstrip("/")
        heard: asyncio.Queue[ActionRequest] = asyncio.Queue()

        def answer(_key: str, request: ActionRequest) -> None:  # vehicle 2's agent
            heard.put_nowait(request)
            if request.applies_to(2):
                detail = f"hold from {request.origin}: holding position"
                event = StatusEvent(id=2, t=bus_clock(), seq=1, status="holding", detail=detail)
                served.agents.publish(keys.vehicle(MISSION, 2, "status"), event)

        served.agents.subscribe(keys.action(MISSION), ActionRequest, answer)
        assert await served.station.bus.wait_matching(keys.action(MISSION), WAIT)
        async with http.get(url + "api/layout") as response:
            assert (await response.json())["view_only"] is False
        good = {"action": "hold", "vehicles": [2], "confirmed": True}
        fine = {KEY_HEADER: KEY, "Origin": origin, "Content-Type": "application/json"}
        for headers, body, status, says in (
            ({**fine, KEY_HEADER: ""}, good, 403, f"{KEY_HEADER}: not this console's key"),
            ({**fine, KEY_HEADER: KEY[:-1]}, good, 403, f"{KEY_HEADER}: not this console's key"),
            ({k: v for k, v in fine.items() if k != KEY_HEADER}, good, 403, KEY_HEADER),
            ({**fine, "Origin": "http://evil.example"}, good, 403, "Origin: commands come from"),
            ({k: v for k, v in fine.items() if k != "Origin"}, good, 403, "Origin:"),
            ({**fine, "Content-Type": "text/plain"}, good, 415, "Content-Type: application/json"),
            (fine, "{not json", 400, "body: not JSON"),
            (fine, [1], 400, "body: a JSON object"),
            (fine, {**good, "action": "fly-away"}, 400, "action: one of arm-takeoff, start"),
            (fine, {**good, "vehicles": [0]}, 400, "vehicles: a list of vehicle ids 1..65535"),
            (fine, {**good, "vehicles": [2.0]}, 400, "vehicles: a list of vehicle ids"),
            (fine, {**good, "vehicles": "2"}, 400, "vehicles: a list of vehicle ids"),
            (fine, {**good, "confirmed": "yes"}, 400, "confirmed: must be true"),
            (fine, {**good, "extra": 1}, 400, "extra: unknown field"),
            (fine, {**good, "pad": "x" * MAX_BODY}, 413, ""),
        ):
            data = body if isinstance(body, str) else json.dumps(body)
            async with http.post(url + "api/action", data=data, headers=headers) as response:
                text = await response.text()
                assert response.status == status and says in text, (status, says, text)
                assert status == 413 or text.count("\n") == 1, text  # one line
        assert heard.empty()  # nothing refused reached the bus
        async with http.post(url + "api/action", json=good, headers=fine) as response:
            sent = await response.json()
            assert response.status == 200, sent
        assert (sent["action"], sent["vehicles"], sent["addressed"]) == ("hold", [2], [2])
        async with asyncio.timeout(WAIT):
            request = await heard.get()
        assert (request.action, request.vehicles, request.origin) == ("hold", (2,), "web console")
        assert request.seq == sent["seq"]
        async with asyncio.timeout(WAIT):
            while True:  # the outcome reaches the frames
                async with http.get(url + "api/frame") as response:
                    (told,) = (await response.json())["actions"]
                if told["outcomes"]:
                    break
                await asyncio.sleep(0.05)
        assert told["outcomes"] == {"2": {"done": True, "detail": "holding position"}}
        assert told["summary"] == "hold vehicle 2: done"
    async with _served() as served, aiohttp.ClientSession() as http:  # view only
        async with http.post(served.url + "api/action", json=good, headers=fine) as response:
            assert response.status == 403
            assert "view only: start the console with --web-control" in await response.text()
        async with http.get(served.url + "api/frame") as response:
            assert "actions" not in await response.json()


def test_commands_need_control_the_key_and_the_own_origin_and_report_outcomes() -> None:
    asyncio.run(_commands())


def test_only_web_loads_the_web_library() -> None:
    """The station, its terminal view and the agents never import aiohttp."""
    probe = (
        "import sys\nfrom gcs.cli import main\n"
        "try:\n    main(['gcs', '--help'])\nexcept SystemExit:\n    pass\n"
        "import gcs.gcs_command, gcs.station, gcs.live_view, gcs.up, vehicle_link.agent_command\n"
        "print('aiohttp' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=60, check=False)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "False"


def test_a_busy_or_malformed_web_address_is_one_line() -> None:
    def station(web: str) -> subprocess.CompletedProcess[str]:
        argv = swarm("gcs", "--mission", MISSION, "--headless", "--web", web,
                     "--zenoh-listen", zenoh_endpoint())  # fmt: skip
        return subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)

    port = free_port()
    with socket.create_server(("127.0.0.1", port)):
        busy = station(f"127.0.0.1:{port}")
    bad = station("127.0.0.1:http")
    up = subprocess.run(swarm("up", MISSION, "--web", "0"), capture_output=True, text=True,
                        timeout=60, check=False)  # fmt: skip
    for result, says in (
        (busy, f"swarm: error: --web: 127.0.0.1:{port}: "),
        (bad, "swarm: error: --web: '127.0.0.1:http' is not [HOST:]PORT"),
        (up, "swarm: error: --web: give a port (0 would pick one nobody is told)"),
    ):
        assert result.returncode == 2, result.stderr
        lines = [line for line in result.stderr.splitlines() if line.startswith("swarm: error")]
        assert len(lines) == 1 and lines[0].startswith(says), result.stderr
