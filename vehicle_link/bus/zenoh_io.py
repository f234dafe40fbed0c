"""Zenoh I/O of the swarm bus: the one module that talks to Zenoh.

`Bus` owns one Zenoh session and everything declared on it. Zenoh calls its handlers on
its own threads; `Bus` decodes there and hands messages to the asyncio loop with
`call_soon_threadsafe`, so application callbacks always run on the loop, in arrival order.
Malformed payloads are dropped and counted in `Bus.drops` by (key, reason). Publishing
encodes (and validates) on the caller's thread and hands the bytes to one putting thread
per session, in order: a put waits for the GIL on its way back out of Zenoh, which in a
process of many agents and their MAVLink threads took some 0.6 ms a put, and the loop need
not wait with it.
"""

from __future__ import annotations

import asyncio
import json
import queue
import re
import threading
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import zenoh

from vehicle_link.bus.schema import BusDecodeError, M, Message, decode, encode
from vehicle_link.bus.tls import BusSecurity, check_private_keys
from vehicle_link.errors import EndpointError

BUS_MODES = ("peer", "client", "router")
#: Seconds a client session keeps trying its endpoints when it opens (a peer does not wait).
CLIENT_CONNECT_TIMEOUT = 30.0
#: What a session gets for a setting that neither `BusConfig` nor its file sets (Zenoh's own
#: defaults would listen on every interface and scout by multicast).
DEFAULTS: dict[str, Any] = {
    "mode": "peer",
    "connect/endpoints": [],
    "listen/endpoints": [],
    "scouting/multicast/enabled": False,
}
#: Where Zenoh's messages say which line of its own source raised them.
_SOURCE_SITE = re.compile(r" at \S+\.rs:\d+\.?")
#: A JSON5 syntax error: "--> LINE:COLUMN ... = REASON".
_SYNTAX = re.compile(r"-->\s*(\d+):(\d+).*=\s*(.+)", re.DOTALL)
#: A value error: 'msg: "REASON", location: Some(Location { line: L, column: C })'.
_VALUE = re.compile(r'msg: "(.+?)", location: Some\(Location \{ line: (\d+), column: (\d+)')


class ZenohConfigError(ValueError):
    """A Zenoh configuration file that cannot be used; the message is one line, "zenoh-config:
    FILE: REASON"."""


def _reason(error: zenoh.ZError) -> str:
    """Zenoh's error message as one line: the reason and where in the file it is."""
    text = _SOURCE_SITE.sub("", str(error))
    if found := _SYNTAX.search(text):
        return f"line {found[1]}, column {found[2]}: {found[3].strip()}"
    if found := _VALUE.search(text):
        return f"line {found[2]}, column {found[3]}: {found[1]}"
    return " ".join(text.split())


def _open_failure(config: BusConfig, error: zenoh.ZError) -> str:
    """Why a session of config did not open, as one line naming the option at fault:
    --zenoh-listen when a listener failed, else --zenoh-connect (or the bus, with neither)."""
    reason = _reason(error)
    if config.listen and ("listener" in reason or "port" in reason):
        return f"--zenoh-listen: {' '.join(config.listen)}: {reason}"
    if config.connect:
        if reason.startswith("Unable to connect"):  # no session answered there in time
            reason = "nothing answered there (is the ground station or router listening on it?)"
        return f"--zenoh-connect: {' '.join(config.connect)}: {reason}"
    return f"zenoh: the bus session did not open: {reason}"


def _check_endpoints(endpoints: Iterable[str], security: BusSecurity | None) -> None:
    for endpoint in endpoints:
        protocol, _, address = endpoint.partition("/")
        if not protocol or not address:
            raise ValueError(f"endpoint: expected PROTOCOL/ADDRESS, got {endpoint!r}")
        if security is not None and protocol != "tls":
            raise ValueError(f"endpoint: with keys, expected tls/HOST:PORT, got {endpoint!r}")


def _setting(config: zenoh.Config, path: str) -> Any:
    return json.loads(config.get_json(path))


def _endpoints(config: zenoh.Config, mode: str) -> list[str]:
    """The endpoints a session of `mode` connects to and listens on (a file may give a list
    per mode: {"peer": [...], "client": [...]})."""
    found: list[str] = []
    for kind in ("connect", "listen"):
        value = _setting(config, f"{kind}/endpoints")
        found.extend(value.get(mode, []) if isinstance(value, dict) else value)
    return found


@dataclass(frozen=True)
class BusConfig:
    """Zenoh session settings. Endpoints look like "tcp/127.0.0.1:7447".

    A `config_file` (Zenoh JSON5) is read first and the settings given here override it;
    one left unset (None, or no endpoints) keeps the file's value, and one that the file
    leaves at Zenoh's default too gets `DEFAULTS` (peer, no endpoints, no multicast
    scouting). A client waits CLIENT_CONNECT_TIMEOUT s for its endpoints unless the file
    sets connect/timeout_ms. With `security` (TLS identity and access control, see
    `vehicle_link.bus.tls`) every endpoint, the file's included, is tls/. The file is read
    and checked on construction: ZenohConfigError if it cannot be used, ValueError for a
    bad setting given here."""

    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool | None = None
    config_file: Path | None = None
    security: BusSecurity | None = None

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in BUS_MODES:
            raise ValueError(f"mode: one of {', '.join(BUS_MODES)}, got {self.mode!r}")
        _check_endpoints((*self.connect, *self.listen), self.security)
        self.to_zenoh()

    def _file(self) -> zenoh.Config:
        """The file's configuration; ZenohConfigError if it cannot be read or names a TLS
        private key that group or others may access."""
        if self.config_file is None:
            return zenoh.Config()
        try:
            config = zenoh.Config.from_file(str(self.config_file))
            check_private_keys(config)
        except zenoh.ZError as exc:
            raise ZenohConfigError(f"zenoh-config: {self.config_file}: {_reason(exc)}") from None
        except ValueError as exc:
            raise ZenohConfigError(f"zenoh-config: {exc}") from None
        return config

    def to_zenoh(self) -> zenoh.Config:
        config, built_in = self._file(), zenoh.Config()
        given = {
            "mode": self.mode,
            "connect/endpoints": list(self.connect) or None,
            "listen/endpoints": list(self.listen) or None,
            "scouting/multicast/enabled": self.multicast_scouting,
        }
        for path, value in given.items():
            if value is not None:
                config.insert_json5(path, json.dumps(value))
            elif config.get_json(path) == built_in.get_json(path):
                config.insert_json5(path, json.dumps(DEFAULTS[path]))
        mode = _setting(config, "mode")
        if mode == "client" and _setting(config, "connect/timeout_ms") is None:
            config.insert_json5("connect/timeout_ms", json.dumps(int(CLIENT_CONNECT_TIMEOUT * 1e3)))
        for path, value in (self.security.zenoh_settings() if self.security else {}).items():
            config.insert_json5(path, json.dumps(value))
        if self.config_file is not None:  # the given endpoints were checked already
            try:
                _check_endpoints(_endpoints(config, mode), self.security)
            except ValueError as exc:
                raise ZenohConfigError(f"zenoh-config: {self.config_file}: {exc}") from None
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
        self._outgoing: queue.SimpleQueue[tuple[zenoh.Publisher, bytes] | None] = (
            queue.SimpleQueue()
        )
        self._putter: threading.Thread | None = None

    async def __aenter__(self) -> Self:
        self._loop = asyncio.get_running_loop()
        try:
            self._session = await asyncio.to_thread(zenoh.open, self.config.to_zenoh())
        except zenoh.ZError as exc:
            raise EndpointError(_open_failure(self.config, exc)) from None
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
        subscribers keeps the interpreter from exiting). What was published is put first."""
        if self._putter is not None:
            self._outgoing.put(None)
            self._putter.join()
            self._putter = None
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
        """Encode a message and queue it for the putting thread, which puts it on key
        (a declared publisher per key is reused)."""
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self.session.declare_publisher(key)
            self._publishers[key] = publisher
            self._declared.append(publisher)
        self._outgoing.put((publisher, encode(message)))
        if self._putter is None:
            self._putter = threading.Thread(target=self._put, name="bus put", daemon=True)
            self._putter.start()

    def _put(self) -> None:
        """The putting thread: the queued payloads in order, until the None of close()."""
        while (item := self._outgoing.get()) is not None:
            publisher, payload = item
            try:
                publisher.put(payload)
            except zenoh.ZError as exc:  # a session closing under it
                self._post(self._drop, str(publisher.key_expr), f"put failed: {exc}")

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

    def subscribe_raw(
        self, key: str, on_payload: Callable[[str, bytes], None], *, remote_only: bool = False
    ) -> None:
        """Call on_payload(key, payload) on the loop for every sample on key, undecoded
        (recorders and monitors; they decode, or count, themselves); `remote_only`: not
        the samples this session put itself."""

        def handler(sample: zenoh.Sample) -> None:
            self._post(on_payload, str(sample.key_expr), sample.payload.to_bytes())

        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        self._declared.append(self.session.declare_subscriber(key, handler, allowed_origin=origin))

    def _deliver(self, on_message: Callable[[str, M], None], key: str, message: M) -> None:
        self.received[key] += 1
        on_message(key, message)

    def declare_presence(self, key: str) -> None:
        """Declare a liveliness token on key for the life of the session."""
        self._declared.append(self.session.liveliness().declare_token(key))

    async def alive(self, key: str, timeout: float = 1.0) -> list[str]:
        """The keys of the liveliness tokens matching key alive on the bus now (a query
        answered within timeout s)."""

        def query() -> list[str]:
            replies = self.session.liveliness().get(key, timeout=timeout)
            return [str(r.ok.key_expr) for r in replies if r.ok is not None]

        return await asyncio.to_thread(query)

    def watch_presence(self, key: str, on_change: Callable[[str, bool], None]) -> None:
        """Call on_change(token_key, alive) on the loop for tokens matching key, starting
        with the ones already alive."""

        def handler(sample: zenoh.Sample) -> None:
            alive = sample.kind == zenoh.SampleKind.PUT
            self._post(on_change, str(sample.key_expr), alive)

        subscriber = self.session.liveliness().declare_subscriber(key, handler, history=True)
        self._declared.append(subscriber)
