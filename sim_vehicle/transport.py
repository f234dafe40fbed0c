"""Sockets: one endpoint per vehicle, laid out like SITL (asyncio).

ArduPilot layout: a TCP server per vehicle (any number of clients, each with its own parser).
PX4 layout: a UDP socket per vehicle that sends to a fixed remote port and answers whoever
talks back. Received bytes go to a `Sink` with the link to reply on.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable

from sim_vehicle.codec import Counters, Message, Parser

#: A TCP client whose send buffer grows past this many bytes gets no telemetry until it drains.
MAX_BUFFERED = 1 << 20


class Link:
    """One peer of a vehicle endpoint."""

    def send(self, data: bytes) -> None:  # pragma: no cover - interface
        raise NotImplementedError


Sink = Callable[[Link, list[Message]], None]


class Endpoint:
    """A vehicle's endpoint: its links, and where received messages go."""

    def __init__(self, sink: Sink, counters: Counters, key: bytes | None) -> None:
        self.sink, self.counters, self.key = sink, counters, key
        self.links: list[Link] = []
        self.address: tuple[str, int] = ("", 0)
        self.dropped_tx = 0

    def broadcast(self, data: bytes) -> None:
        for link in self.links:
            link.send(data)

    async def close(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError


class _TcpLink(Link):
    def __init__(self, writer: asyncio.StreamWriter, endpoint: Endpoint) -> None:
        self.writer, self.endpoint = writer, endpoint

    def send(self, data: bytes) -> None:
        transport = self.writer.transport
        if transport.is_closing():
            return
        if transport.get_write_buffer_size() > MAX_BUFFERED:
            self.endpoint.dropped_tx += 1
            return
        self.writer.write(data)


class TcpEndpoint(Endpoint):
    """A TCP server (ArduPilot SITL SERIAL0 style)."""

    def __init__(self, sink: Sink, counters: Counters, key: bytes | None) -> None:
        super().__init__(sink, counters, key)
        self.server: asyncio.Server | None = None
        self._clients: set[asyncio.Task[None]] = set()

    async def open(self, host: str, port: int) -> None:
        self.server = await asyncio.start_server(self._client, host, port)
        sock = self.server.sockets[0].getsockname()
        self.address = (str(sock[0]), int(sock[1]))

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._clients.add(task)
        link = _TcpLink(writer, self)
        parser = Parser(self.counters, self.key)
        self.links.append(link)
        try:
            while data := await reader.read(65536):
                self.sink(link, parser.parse(data))
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            self.links.remove(link)
            writer.close()
            # Never end cancelled: asyncio's server callback (Python 3.11) asks the finished
            # client task for its exception, which raises on a cancelled task and is logged
            # as a crash; close() cancels a client that may already be closing here.
            with contextlib.suppress(Exception, asyncio.CancelledError):
                await writer.wait_closed()
            if task is not None:
                self._clients.discard(task)

    async def close(self) -> None:
        if self.server is not None:
            self.server.close()
            for task in list(self._clients):
                task.cancel()
            for task in list(self._clients):
                with contextlib.suppress(BaseException):
                    await task
            await self.server.wait_closed()


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, endpoint: UdpEndpoint) -> None:
        self.endpoint = endpoint

    def datagram_received(self, data: bytes, addr: tuple[str | int, ...]) -> None:
        self.endpoint.received(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        self.endpoint.errors += 1


class UdpEndpoint(Endpoint, Link):
    """A UDP socket that sends to `remote` and follows whoever talks back (PX4 SITL style)."""

    def __init__(self, sink: Sink, counters: Counters, key: bytes | None) -> None:
        super().__init__(sink, counters, key)
        self.transport: asyncio.DatagramTransport | None = None
        self.remote: tuple[str, int] = ("127.0.0.1", 0)
        self.errors = 0  # ICMP errors (nobody listening yet on the remote port)
        self._parser = Parser(counters, key)

    async def open(self, host: str, port: int, remote: tuple[str, int]) -> None:
        self.remote = remote
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(
            lambda: _UdpProtocol(self), local_addr=(host, port)
        )
        sock = self.transport.get_extra_info("sockname")
        self.address = (str(sock[0]), int(sock[1]))
        self.links = [self]

    def received(self, data: bytes, addr: tuple[str, int]) -> None:
        msgs = self._parser.parse_datagram(data)
        if msgs:
            self.remote = addr
        self.sink(self, msgs)

    def send(self, data: bytes) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(data, self.remote)

    async def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
