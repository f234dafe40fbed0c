"""The web console's server: the page, its files and a server-sent event stream of frames,
served by the ground station's own process on its asyncio loop (aiohttp; imported only
when `--web` is given).

    GET /             the page (static/index.html), its scripts and style under /static/
    GET /api/layout   the mission's fixed geometry (`gcs.web.frames.layout`)
    GET /api/frame    the frame now (`gcs.web.frames.frame`); ?t=T: at bus time T (a
                      replay only, `gcs.web.replay`)
    GET /api/stream   text/event-stream: one `layout` event, then a `frame` event
                      UPDATE_HZ times a second
    POST /api/action  an operator action for some vehicles (`gcs.web.control`), only when
                      the console was started with control; else 403

Frames are built once per tick for every client, and only while a client is connected; a
client that reads slower than the ticks gets the newest frame each time it is ready (never
a backlog), and one that does not read for WRITE_TIMEOUT s is dropped. Without control the
page is view only: nothing a client sends is acted on. With it, a command needs the
console's key and its own Origin (`gcs.web.control`). Protection: it listens on loopback
unless told otherwise; a request whose Host header is not this machine's is refused while
it does (a web page elsewhere cannot read the stream through a DNS name pointed at
127.0.0.1); every response forbids loading anything from elsewhere (CSP) and being framed;
at most MAX_CLIENTS streams at once; a command's body is at most MAX_BODY bytes.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, Protocol

from aiohttp import web

from gcs.station import GroundStation
from gcs.web.address import KEY_HEADER, WebAddress
from gcs.web.control import ActionDesk
from gcs.web.frames import frame, layout
from gcs.web.truth import TruthTail
from vehicle_link.errors import EndpointError

log = logging.getLogger(__name__)

#: Frames a second sent to each page (the page's own counter measures what arrives).
UPDATE_HZ = 20.0
MAX_CLIENTS = 16
MAX_BODY = 4096  # bytes of a command
WRITE_TIMEOUT = 5.0  # s a client may take to read one frame
STATIC = Path(__file__).parent / "static"
LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1", "[::1]"})
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}

Json = dict[str, Any]
Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]


class FrameSource(Protocol):
    """What the page shows: the fixed layout, and the frame now or at bus time t (s; a
    source that has no past raises ValueError("t: ...") for one)."""

    def layout(self) -> Json: ...

    def frame(self, t: float | None = None) -> Json: ...


class StationSource:
    """Frames of a live ground station (its snapshots) and, when given, the truth log and
    the page's commands with their outcomes (`desk`: the console commands)."""

    def __init__(
        self, station: GroundStation, truth: TruthTail | None = None, desk: ActionDesk | None = None
    ) -> None:
        self.station, self.truth, self.desk = station, truth, desk
        self.scenario = station.config.scenario

    def layout(self) -> Json:
        return layout(self.scenario, UPDATE_HZ, control=self.desk is not None)

    def frame(self, t: float | None = None) -> Json:
        if t is not None:
            raise ValueError("t: a live ground station shows only its present")
        truth = self.truth.latest() if self.truth is not None else None
        record = frame(self.station.snapshot(), self.scenario.origin, truth)
        if self.desk is not None:
            record["actions"] = self.desk.records()
        return record


def encode_json(record: Json) -> str:
    """Compact JSON; ValueError for a NaN or an infinity (the page could not parse it)."""
    return json.dumps(record, separators=(",", ":"), allow_nan=False)


def _refused(status: int, reason: str) -> web.Response:
    """A refusal whose body is the reason (one line)."""
    log.warning("web console: command refused (%d): %s", status, reason)
    return web.Response(status=status, text=f"{reason}\n")


def _host_name(host_header: str) -> str:
    """The host of a Host header, without its port ("[::1]:8000" -> "[::1]")."""
    if host_header.startswith("["):
        return host_header.split("]", 1)[0] + "]"
    return host_header.rsplit(":", 1)[0] if host_header.count(":") == 1 else host_header


class WebConsole:
    """`url = await console.start()`, then `await console.run(stop)` until stop is set."""

    def __init__(
        self,
        source: FrameSource,
        address: WebAddress,
        rate: float = UPDATE_HZ,
        desk: ActionDesk | None = None,
    ):
        self.source, self.address, self.period, self.desk = source, address, 1.0 / rate, desk
        self.clients = 0
        self.encode_failures = 0  # frames not sent: a value JSON cannot carry
        self._message = b""  # the newest frame as an event
        self._tick = asyncio.Event()  # replaced at every frame: set wakes the streams
        self._closing = False
        app = web.Application(middlewares=[self._guard], client_max_size=MAX_BODY)
        app.router.add_get("/", self._index)
        app.router.add_get("/api/layout", self._layout)
        app.router.add_get("/api/frame", self._frame)
        app.router.add_get("/api/stream", self._stream)
        app.router.add_post("/api/action", self._action)
        app.router.add_static("/static", STATIC, show_index=False, follow_symlinks=False)
        self._runner = web.AppRunner(app, access_log=None, shutdown_timeout=1.0)

    async def start(self) -> str:
        """Listen; the page's URL. EndpointError when the address cannot be bound."""
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.address.host, self.address.port)
        try:
            await site.start()
        except OSError as exc:
            await self._runner.cleanup()
            where = f"{self.address.host}:{self.address.port}"
            raise EndpointError(f"--web: {where}: {exc.strerror or exc}") from None
        host, port = self._runner.addresses[0][:2]
        url = f"http://{f'[{host}]' if ':' in host else host}:{port}/"
        if not self.address.loopback:
            log.warning(
                "web console on %s is reachable from other hosts: whoever reaches it sees "
                "the mission (%s)",
                url,
                "commands need the key" if self.desk else "view only, no login",
            )
        return url

    async def run(self, stop: asyncio.Event) -> None:
        """Build and hand out a frame every period while a client listens, until stop."""
        loop = asyncio.get_running_loop()
        due = loop.time()
        try:
            while not stop.is_set():
                if self.clients:
                    self._publish()
                due = max(due + self.period, loop.time())  # on schedule, never catching up
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), due - loop.time())
        finally:
            self._closing = True
            self._tick.set()
            await self._runner.cleanup()

    def _publish(self) -> None:
        try:
            data = encode_json(self.source.frame())
        except ValueError as exc:  # a value the page cannot take: skip this frame
            self.encode_failures += 1
            log.warning("web console: frame not sent: %s", exc)
            return
        self._message = f"event: frame\ndata: {data}\n\n".encode()
        tick, self._tick = self._tick, asyncio.Event()
        tick.set()

    # --- HTTP -----------------------------------------------------------------------------
    @web.middleware
    async def _guard(self, request: web.Request, handler: Handler) -> web.StreamResponse:
        """Refuse a foreign Host while on loopback; the security headers on every answer."""
        if self.address.loopback and _host_name(request.host) not in (
            LOOPBACK_NAMES | {self.address.host}
        ):
            response: web.StreamResponse = web.Response(status=403, text="unknown Host\n")
        else:
            try:
                response = await handler(request)
            except web.HTTPException as exc:
                response = web.Response(status=exc.status, text=f"{exc.reason}\n")
        if not response.prepared:
            response.headers.update(SECURITY_HEADERS)
        return response

    async def _index(self, _request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC / "index.html")

    async def _layout(self, _request: web.Request) -> web.StreamResponse:
        return web.json_response(self.source.layout(), dumps=encode_json)

    async def _frame(self, request: web.Request) -> web.StreamResponse:
        """The frame now, or at ?t= (a finite bus time, s); 400 naming the reason."""
        text = request.query.get("t")
        t = None
        if text is not None:
            try:
                t = float(text)
            except ValueError:
                t = math.nan
            if not math.isfinite(t):
                return web.Response(status=400, text=f"t: must be a bus time (s), got {text!r}\n")
        try:
            record = self.source.frame(t)
        except ValueError as exc:  # a time this source has not
            return web.Response(status=400, text=f"{exc}\n")
        return web.json_response(record, dumps=encode_json)

    async def _action(self, request: web.Request) -> web.StreamResponse:
        """A command (`gcs.web.control`): 403 without control, with a foreign Origin or a
        wrong key; 415 unless JSON; 400 naming the field; else the request sent."""
        if self.desk is None:
            return _refused(403, "view only: start the console with --web-control to command")
        if request.headers.get("Origin") != f"{request.scheme}://{request.host}":
            return _refused(403, "Origin: commands come from the console's own page")
        if not self.desk.allows(request.headers.get(KEY_HEADER)):
            return _refused(403, f"{KEY_HEADER}: not this console's key (see its address)")
        if request.content_type != "application/json":
            return _refused(415, "Content-Type: application/json")
        try:
            body = json.loads(await request.text())
        except (ValueError, UnicodeDecodeError):
            return _refused(400, "body: not JSON")
        try:
            sent = self.desk.command(body)
        except ValueError as exc:
            return _refused(400, str(exc))
        return web.json_response(sent, dumps=encode_json)

    async def _stream(self, request: web.Request) -> web.StreamResponse:
        if self.clients >= MAX_CLIENTS:
            return web.Response(status=503, text=f"at most {MAX_CLIENTS} pages at once\n")
        response = web.StreamResponse(
            headers={**SECURITY_HEADERS, "Content-Type": "text/event-stream"}
        )
        await response.prepare(request)
        self.clients += 1
        try:
            hello = f"retry: 1000\nevent: layout\ndata: {encode_json(self.source.layout())}\n\n"
            await response.write(hello.encode())
            while not self._closing:
                tick = self._tick
                await tick.wait()
                if self._closing:
                    break
                async with asyncio.timeout(WRITE_TIMEOUT):
                    await response.write(self._message)
        except (ConnectionError, TimeoutError):
            pass  # the page went away, or stopped reading: forget it
        finally:
            self.clients -= 1
        return response
