"""Zenoh I/O of the swarm bus: the one module that talks to Zenoh.

`Bus` owns one Zenoh session and everything declared on it. Zenoh calls its handlers on
its own threads; `Bus` decodes there and hands messages to the asyncio loop with
`call_soon_threadsafe`, so application callbacks always run on the loop, in arrival order.
Malformed payloads are dropped and counted in `Bus.drops` by (key, reason).
"""

from __future__ import annotations

import asyncio
import json
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import zenoh

from vehicle_link.bus.schema import BusDecodeError, M, Message, decode, encode
from vehicle_link.bus.tls import BusSecurity

BUS_MODES = ("peer", "client", "router")
#: Seconds a client session keeps trying its endpoints when it opens (a peer does not wait).
CLIENT_CONNECT_TIMEOUT = 30.0


@dataclass(frozen=True)
class BusConfig:
    """Zenoh session settings. Endpoints look like "tcp/127.0.0.1:7447". A `config_file`
    (Zenoh JSON5) is read first; the explicit settings here override it. With `security`
    (TLS identity and access control, see `vehicle_link.bus.tls`) every endpoint is tls/."""

    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    config_file: Path | None = None
    security: BusSecurity | None = None

    def __post_init__(self) -> None:
        if self.mode not in BUS_MODES:
            raise ValueError(f"mode: one of {', '.join(BUS_MODES)}, got {self.mode!r}")
        for endpoint in (*self.connect, *self.listen):
            if "/" not in endpoint:
                raise ValueError(f"endpoint: expected PROTOCOL/ADDRESS, got {endpoint!r}")
            if self.security is not None and not endpoint.startswith("tls/"):
                raise ValueError(f"endpoint: with keys, expected tls/HOST:PORT, got {endpoint!r}")

    def to_zenoh(self) -> zenoh.Config:
        if self.config_file is not None:
            config = zenoh.Config.from_file(str(self.config_file))
        else:
            config = zenoh.Config()
        config.insert_json5("mode", json.dumps(self.mode))
        config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        config.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        config.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        if self.mode == "client":  # wait for the hub to come up rather than fail at once
            config.insert_json5("connect/timeout_ms", json.dumps(int(CLIENT_CONNECT_TIMEOUT * 1e3)))
        for path, value in (self.security.zenoh_settings() if self.security else {}).items():
            config.insert_json5(path, json.dumps(value))
        return config


class Bus:
    """One Zenoh session: `async with Bus(config) as bus: ...`."""

    def __init__(self, config: BusConfig) -> None:
        self.config = config
        self.drops: Counter[tuple[str, str]] = Counter()
        self.received: Counter[str] = Counter()
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._declared: list[Any] = []
        self._publishers: dict[str, zenoh.Publisher] = {}

    async def __aenter__(self) -> Self:
        self._loop = asyncio.get_running_loop()
        self._session = await asyncio.to_thread(zenoh.open, self.config.to_zenoh())
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await asyncio.to_thread(self.close)

    def close(self) -> None:
        """Undeclare everything and close the session (a session left open with callback
        subscribers keeps the interpreter from exiting)."""
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared.clear()
        self._publishers.clear()
        session: Any = self._session  # the zenoh stubs leave close() untyped
        if session is not None and not session.is_closed():
            session.close()

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("the bus is not open: use `async with Bus(config)`")
        return self._session

    def _post(self, callback: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(callback, *args)

    def _drop(self, key: str, reason: str) -> None:
        self.drops[(key, reason)] += 1

    def publish(self, key: str, message: Message) -> None:
        """Encode and put a message on key (a declared publisher per key is reused)."""
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self.session.declare_publisher(key)
            self._publishers[key] = publisher
            self._declared.append(publisher)
        publisher.put(encode(message))

    def put_raw(self, key: str, payload: bytes) -> None:
        """Put raw bytes on key (tests and tools that inject payloads)."""
        self.session.put(key, payload)

    async def wait_matching(self, key: str, timeout: float) -> bool:
        """Wait until some subscriber matches a publisher on key; False on timeout."""
        if key not in self._publishers:
            self._publishers[key] = self.session.declare_publisher(key)
            self._declared.append(self._publishers[key])
        publisher = self._publishers[key]
        matched = asyncio.Event()
        listener: Any = publisher.declare_matching_listener(
            lambda status: self._post(matched.set) if status.matching else None
        )
        # The status object is always truthy: its `.matching` field is the answer.
        status: Any = publisher.matching_status
        try:
            if status.matching:
                return True
            await asyncio.wait_for(matched.wait(), timeout)
            return True
        except TimeoutError:
            return False
        finally:
            listener.undeclare()

    def subscribe(self, key: str, kind: type[M], on_message: Callable[[str, M], None]) -> None:
        """Call on_message(key, message) on the loop for every valid `kind` payload on key
        (a key expression; wildcards allowed); drop and count the others."""

        def handler(sample: zenoh.Sample) -> None:
            sample_key = str(sample.key_expr)
            try:
                message = decode(sample.payload.to_bytes(), kind)
            except BusDecodeError as exc:
                self._post(self._drop, sample_key, str(exc))
                return
            self._post(self._deliver, on_message, sample_key, message)

        self._declared.append(self.session.declare_subscriber(key, handler))

    def subscribe_raw(self, key: str, on_payload: Callable[[str, bytes], None]) -> None:
        """Call on_payload(key, payload) on the loop for every sample on key, undecoded
        (recorders and monitors; they decode, or count, themselves)."""

        def handler(sample: zenoh.Sample) -> None:
            self._post(on_payload, str(sample.key_expr), sample.payload.to_bytes())

        self._declared.append(self.session.declare_subscriber(key, handler))

    def _deliver(self, on_message: Callable[[str, M], None], key: str, message: M) -> None:
        self.received[key] += 1
        on_message(key, message)

    def declare_presence(self, key: str) -> None:
        """Declare a liveliness token on key for the life of the session."""
        self._declared.append(self.session.liveliness().declare_token(key))

    def watch_presence(self, key: str, on_change: Callable[[str, bool], None]) -> None:
        """Call on_change(token_key, alive) on the loop for tokens matching key, starting
        with the ones already alive."""

        def handler(sample: zenoh.Sample) -> None:
            alive = sample.kind == zenoh.SampleKind.PUT
            self._post(on_change, str(sample.key_expr), alive)

        subscriber = self.session.liveliness().declare_subscriber(key, handler, history=True)
        self._declared.append(subscriber)
