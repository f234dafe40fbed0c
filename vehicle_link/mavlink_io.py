"""MAVLink I/O of an agent: one connection to one autopilot, with exactly one reader.

The reader runs on the asyncio loop: the connection's socket (or serial port) is watched
with `add_reader`; what has arrived is parsed when it is readable and handed to the
subscribers, on the loop. A TCP connection whose peer closed or reset it is reconnected on
a thread, so the loop never blocks on a connect. Sending, on a UDP or TCP socket to an
address, writes at once from the loop (such a socket never blocks); on a serial port, or to
a host given by name, the message is queued for a writer thread, so the loop never waits
for a line or a name lookup. (A process of 100 agents thus has no MAVLink thread where it
had 200, each handing the GIL to and from the loop.) Connection strings are the ones users
know from MAVProxy and pymavlink: `udpin:HOST:PORT`, `udpout:HOST:PORT`, `tcp:HOST:PORT`,
and serial `DEVICE,BAUD` (e.g. `/dev/ttyUSB0,57600`). Optionally every message read or
written goes to a tlog. With a signing key, incoming frames pass `vehicle_link.signing`'s
strict check instead of pymavlink's (which a forged frame can use to lock the vehicle out).
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import os
import queue
import socket
import struct
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# pymavlink picks MAVLink 1 framing unless MAVLINK20 is set when it loads its dialect:
# the agent speaks MAVLink 2 (signing and extension fields need it).
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_link.clock import clock
from vehicle_link.signing import SignatureCheck, frame_timestamp

Message = Any  # pymavlink messages are untyped
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
#: Result reported when no COMMAND_ACK arrived after every retry (not a MAV_RESULT value).
RESULT_TIMEOUT = -1
#: pymavlink's BAD_DATA reason for a frame whose signature check failed.
_BAD_SIGNATURE = "Invalid signature"
_URL_PREFIXES = ("udpin:", "udpout:", "tcp:", "tcpin:", "udp:")
#: What pymavlink raises while a connection is down or reconnecting (its TCP reconnect
#: briefly leaves the socket None, hence AttributeError).
_LINK_DOWN = (OSError, ValueError, AttributeError)
_OUTBOX = 200  # messages: 10 s of setpoints at 20 Hz
#: Most messages the reader hands to the loop at once.
_BATCH = 64
#: Seconds between the link's own HEARTBEATs (autopilots watch for a GCS at 1 Hz).
HEARTBEAT_PERIOD = 1.0
#: Seconds between two attempts to bring a connection that is down back (TCP reconnects).
REVIVE_PERIOD = 0.2


@dataclass(frozen=True)
class LinkConfig:
    """url: connection string; source_system/source_component: this agent's MAVLink ids
    (a companion computer, 191, by default); target_system: the autopilot's system id, None
    to take the first autopilot heard; signing_key: 32-byte MAVLink 2 signing key; tlog: a
    telemetry log of every message received and sent on the link (appended, see `Tlog`);
    heartbeat_type: the MAV_TYPE of the link's own 1 Hz HEARTBEAT (a ground station or
    companion by default; a camera component's link says MAV_TYPE_CAMERA)."""

    url: str
    source_system: int = 250
    source_component: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int | None = None
    signing_key: bytes | None = field(default=None, repr=False)
    tlog: Path | None = None
    heartbeat_type: int = mavlink.MAV_TYPE_GCS

    def __post_init__(self) -> None:
        parse_url(self.url)
        if not 1 <= self.source_system <= 255:
            raise ValueError(f"source_system: 1..255, got {self.source_system}")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError("signing_key: must be 32 bytes")


def parse_url(url: str) -> tuple[str, int | None]:
    """(pymavlink device string, serial baud or None) of a connection string."""
    if url.startswith(_URL_PREFIXES):
        host_port = url.split(":", 1)[1]
        host, sep, port = host_port.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"mavlink: expected PREFIX:HOST:PORT, got {url!r}")
        return url, None
    device, sep, baud = url.rpartition(",")
    if sep and device and baud.isdigit():
        return device, int(baud)
    raise ValueError(
        f"mavlink: {url!r} is not udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or DEVICE,BAUD"
    )


def check_signatures_strictly(mav: Any, key: bytes) -> None:
    """Make a pymavlink `MAVLink` object check incoming signatures with `SignatureCheck`
    (its own check would let a forged frame move a stream's timestamp); as pymavlink does,
    an accepted timestamp ahead of ours moves our own signing timestamp up to it."""
    check, state = SignatureCheck(key), mav.signing

    def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        frame = bytes(msgbuf)
        if not check.accept(frame, state.timestamp):
            return False
        state.timestamp = max(state.timestamp, frame_timestamp(frame))
        return True

    mav.check_signature = check_signature


class Tlog:
    """A telemetry log as pymavlink and MAVProxy write it: per message, the time of writing
    in microseconds since the Unix epoch (8 bytes, big-endian), then the message's bytes as
    on the wire. Thread-safe; timestamps never decrease; each record is flushed as it is
    written, so a killed process leaves a log readable up to its last record. A failed
    write (disk full) is counted in `errors`; it never stops the link."""

    def __init__(self, path: Path) -> None:
        try:
            self._file = open(path, "ab")  # noqa: SIM115 (closed by close())
        except OSError as exc:  # not a link problem: the agent must not retry it
            raise RuntimeError(f"tlog: cannot open {path}: {exc.strerror or exc}") from None
        self._lock = threading.Lock()
        self._last = 0
        self.errors = 0

    def write(self, *msgs: Message) -> None:
        """Append msgs, all stamped now, in one write."""
        data = [bytes(msg.get_msgbuf()) for msg in msgs]
        with self._lock:
            if self._file.closed or not data:  # a thread that outlived the link's close
                return
            self._last = max(time.time_ns() // 1000, self._last)
            stamp = struct.pack(">Q", self._last)
            try:
                self._file.write(b"".join(stamp + frame for frame in data))
                self._file.flush()
            except OSError:
                self.errors += 1

    def close(self) -> None:
        with self._lock:
            self._file.close()


def _sends_without_blocking(conn: Any, device: str) -> bool:
    """Whether writing on a pymavlink connection never blocks: a UDP or TCP socket (TCP with
    its reconnects ours, `_redial`) to an address, not a host name (pymavlink resolves one
    as it writes) nor a serial port (its writes wait for the line)."""
    if not isinstance(conn, (mavutil.mavudp, mavutil.mavtcp, mavutil.mavtcpin)):
        return False
    host = device.split(":", 1)[1].rpartition(":")[0]
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def _redial(conn: Any) -> None:
    """Close a pymavlink TCP connection's socket and connect again (blocks; OSError if the
    peer does not answer)."""
    if conn.port is not None:
        conn.port.close()
        conn.port = None
    conn.do_connect()


class MavlinkLink:
    """One MAVLink connection. Use `async with MavlinkLink(config) as link:`."""

    def __init__(self, config: LinkConfig) -> None:
        self.config = config
        self.target_system = config.target_system
        self.received: Counter[str] = Counter()
        self.last: dict[str, Message] = {}
        self.last_heartbeat: float | None = None  # monotonic s
        self.heartbeat: Message | None = None
        self.send_errors = 0
        self._outbox: queue.Queue[Message] = queue.Queue(maxsize=_OUTBOX)
        self._writer: threading.Thread | None = None  # serial links, and hosts by name
        self._beating: asyncio.Task[None] | None = None  # the others' heartbeat
        self._conn: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop = threading.Event()
        self._watched: tuple[Any, int] | None = None  # what the loop reads from, its fd
        self._reviving: asyncio.Task[None] | None = None
        self._subscribers: dict[str, list[Callable[[Message], None]]] = {}
        self._tlog: Tlog | None = None
        self._waiters: list[tuple[str, Callable[[Message], bool], asyncio.Future[Message]]] = []

    async def __aenter__(self) -> MavlinkLink:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def open(self) -> None:
        self._loop = asyncio.get_running_loop()
        device, baud = parse_url(self.config.url)
        if self.config.tlog is not None and self._tlog is None:
            self._tlog = Tlog(self.config.tlog)
        kwargs: dict[str, Any] = {
            "source_system": self.config.source_system,
            "source_component": self.config.source_component,
            "dialect": "ardupilotmega",
            "autoreconnect": True,
            "retries": 0,  # one TCP connect per open (pymavlink's own retries print and sleep)
        }
        if baud is not None:
            kwargs["baud"] = baud
        self._conn = await asyncio.to_thread(mavutil.mavlink_connection, device, **kwargs)
        if isinstance(self._conn, mavutil.mavtcp):  # reconnects are ours, on a thread: a read
            self._conn.autoreconnect = False  # on the loop must never block in a connect
        if self.config.signing_key is not None:
            self._conn.setup_signing(self.config.signing_key, sign_outgoing=True)
            check_signatures_strictly(self._conn.mav, self.config.signing_key)
        self._watch()
        if _sends_without_blocking(self._conn, device):
            self._beating = asyncio.ensure_future(self._beat())
        else:
            self._writer = threading.Thread(
                target=self._write, name=f"mavlink out {device}", daemon=True
            )
            self._writer.start()

    async def close(self) -> None:
        self._stop.set()
        self._unwatch()
        for task in (self._reviving, self._beating):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        if self._writer is not None:
            await asyncio.to_thread(self._writer.join, 5.0)
        if self._conn is not None:
            with contextlib.suppress(*_LINK_DOWN):
                self._conn.close()
        for _, _, future in self._waiters:
            future.cancel()
        self._waiters.clear()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    # --- the one reader -------------------------------------------------------------------
    def _source(self) -> tuple[Any, int] | None:
        """What the connection reads from now and its descriptor, None while it has none (a
        TCP reconnect makes a new socket, maybe with the old one's number; a TCP listener
        reads from its listening socket until a client connects)."""
        port = getattr(self._conn, "port", None)
        if port is None:
            port = getattr(self._conn, "listen", None)
        try:
            return None if port is None else (port, int(port.fileno()))
        except (OSError, ValueError):  # closed
            return None

    def _watch(self) -> None:
        """Read on the loop whenever the connection's descriptor is readable; with none (a
        TCP connection that is down) bring it back on a thread."""
        loop, source = self._loop, self._source()
        if loop is None or self._stop.is_set() or self._reviving is not None:
            return
        if source is not None and self._watched is not None and source[0] is self._watched[0]:
            return
        self._unwatch()
        if source is None:
            self._revive()
            return
        loop.add_reader(source[1], self._readable)
        self._watched = source

    def _unwatch(self) -> None:
        if self._watched is not None and self._loop is not None and not self._loop.is_closed():
            self._loop.remove_reader(self._watched[1])
        self._watched = None

    def _revive(self) -> None:
        """Bring a connection that is down back, then read from it again (`_reconnect`)."""
        if not self._stop.is_set() and (self._reviving is None or self._reviving.done()):
            self._reviving = asyncio.ensure_future(self._reconnect())

    async def _reconnect(self) -> None:
        """Every REVIVE_PERIOD s until the connection is up again (pymavlink may have brought
        it back itself): a TCP one reconnects, on a thread (its connect blocks); another one
        waits for its writer, which reopens it (pymavlink resets a dead serial port when it
        writes)."""
        while not self._stop.is_set():
            await asyncio.sleep(REVIVE_PERIOD)
            down = self._source() is None or self._closed_by_peer()
            if down and isinstance(self._conn, mavutil.mavtcp):
                with contextlib.suppress(*_LINK_DOWN):
                    await asyncio.to_thread(_redial, self._conn)
                down = self._source() is None
            if not down:
                break
        self._reviving = None
        self._watch()

    def _closed_by_peer(self) -> bool:
        """Whether a readable TCP socket says its peer closed or reset it (the read that
        pymavlink would make then reconnects, blocking, where it reads: here, the loop)."""
        port = getattr(self._conn, "port", None)
        if not isinstance(self._conn, mavutil.mavtcp) or not isinstance(port, socket.socket):
            return False
        try:
            return port.recv(1, socket.MSG_PEEK) == b""
        except BlockingIOError:
            return False
        except OSError:
            return True

    def _readable(self) -> None:
        """Take every message parsed or waiting on the connection (at most _BATCH, then
        again at the loop's next turn): one tlog write per batch."""
        if self._stop.is_set():
            return
        if self._closed_by_peer():
            self._unwatch()
            self._revive()
            return
        batch: list[Message] = []
        try:
            while len(batch) < _BATCH:
                if (msg := self._conn.recv_match(blocking=False)) is None:
                    break
                batch.append(msg)
        except _LINK_DOWN:  # a closed or resetting socket: read again once it is back
            self._unwatch()
            self._revive()
        if batch:
            tlog = self._tlog
            if tlog is not None:
                tlog.write(*(m for m in batch if m.get_type() != "BAD_DATA"))
            self._dispatch_batch(batch)
        if len(batch) == _BATCH and self._loop is not None:  # more may be parsed already
            self._loop.call_soon(self._readable)
        self._watch()  # a TCP listener that accepted, a reconnected socket: its new fd

    def _dispatch_batch(self, batch: list[Message]) -> None:
        for msg in batch:
            self._dispatch(msg)

    def _dispatch(self, msg: Message) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.received["BAD_DATA"] += 1
            if msg.reason == _BAD_SIGNATURE:  # unsigned, wrongly signed or replayed
                self.received["bad-signature"] += 1
            return
        if kind == "HEARTBEAT" and self._is_autopilot(msg):
            if self.target_system is None:
                self.target_system = msg.get_srcSystem()
            if msg.get_srcSystem() == self.target_system:
                self.heartbeat = msg
                self.last_heartbeat = clock().monotonic()
        if self.target_system is not None and msg.get_srcSystem() != self.target_system:
            self.received["other-system"] += 1
            return
        self.received[kind] += 1
        self.last[kind] = msg
        for callback in self._subscribers.get(kind, ()):
            callback(msg)
        for waiter in list(self._waiters):
            want, predicate, future = waiter
            if want == kind and not future.done() and predicate(msg):
                future.set_result(msg)
                self._waiters.remove(waiter)

    @staticmethod
    def _is_autopilot(msg: Message) -> bool:
        return bool(
            msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
            and msg.type != mavlink.MAV_TYPE_GCS
            and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
        )

    # --- what the rest of the agent uses --------------------------------------------------
    @property
    def mav(self) -> Any:
        """The pymavlink encoder (`link.mav.command_long_encode(...)`, ...)."""
        return self._conn.mav

    def subscribe(self, kind: str, callback: Callable[[Message], None]) -> None:
        """Call callback(msg) on the loop for every message of type kind from the target."""
        self._subscribers.setdefault(kind, []).append(callback)

    def send(self, msg: Message) -> None:
        """Send a message; never blocks. On a socket that cannot block (UDP, TCP to an
        address) it goes out at once, from the loop; else it is queued for the writer
        thread, and a full queue (link down for a while) drops it and counts it in
        `send_errors`."""
        if self._writer is None:
            self._transmit(msg)
            return
        try:
            self._outbox.put_nowait(msg)
        except queue.Full:
            self.send_errors += 1

    def _heartbeat(self) -> Message:
        """This link's own HEARTBEAT (its `heartbeat_type`), no autopilot."""
        return self._conn.mav.heartbeat_encode(
            self.config.heartbeat_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE,
        )  # fmt: skip

    def _transmit(self, msg: Message) -> None:
        """Write one message on the connection (and the tlog)."""
        try:
            self._conn.mav.send(msg)
        except _LINK_DOWN:  # the failsafe reacts to the missing heartbeat
            self.send_errors += 1
            return
        tlog = self._tlog
        if tlog is not None:
            tlog.write(msg)

    async def _beat(self) -> None:
        """A HEARTBEAT every HEARTBEAT_PERIOD s, from the loop."""
        while not self._stop.is_set():
            self._transmit(self._heartbeat())
            await clock().sleep(HEARTBEAT_PERIOD)

    def _write(self) -> None:
        """The writer thread: queued messages, and a HEARTBEAT every HEARTBEAT_PERIOD s."""
        next_heartbeat = clock().monotonic()
        while not self._stop.is_set():
            now = clock().monotonic()
            if now >= next_heartbeat:
                next_heartbeat = now + HEARTBEAT_PERIOD
                msg = self._heartbeat()
            else:
                try:
                    msg = self._outbox.get(timeout=min(next_heartbeat - now, 0.2))
                except queue.Empty:
                    continue
            self._transmit(msg)

    def sequence_counts(self) -> tuple[int, int]:
        """(lost, received): the messages this connection missed, by the gaps in each
        sender's MAVLink sequence numbers, and those it received (pymavlink's counts; a new
        connection counts from 0)."""
        conn = self._conn
        return (0, 0) if conn is None else (int(conn.mav_loss), int(conn.mav_count))

    def heartbeat_age(self) -> float:
        """Seconds since the autopilot's last heartbeat (inf before the first)."""
        if self.last_heartbeat is None:
            return float("inf")
        return clock().monotonic() - self.last_heartbeat

    async def wait_message(
        self, kind: str, timeout: float, predicate: Callable[[Message], bool] = lambda m: True
    ) -> Message | None:
        """The next message of type kind satisfying predicate, or None after timeout s."""
        return await self.wait_expected(self.expect(kind, predicate), timeout)

    def expect(
        self, kind: str, predicate: Callable[[Message], bool]
    ) -> tuple[str, Callable[[Message], bool], asyncio.Future[Message]]:
        """Register interest in a message before causing it (no reply can be missed)."""
        if self._loop is None:
            raise RuntimeError("the link is not open")
        waiter = (kind, predicate, self._loop.create_future())
        self._waiters.append(waiter)
        return waiter

    async def wait_expected(
        self, waiter: tuple[str, Callable[[Message], bool], asyncio.Future[Message]], timeout: float
    ) -> Message | None:
        try:
            return await clock().wait_for(waiter[2], timeout)
        except TimeoutError:
            return None
        finally:
            if waiter in self._waiters:
                self._waiters.remove(waiter)

    async def wait_autopilot(self, timeout: float) -> Message | None:
        """The first heartbeat of the target autopilot, or None after timeout s."""
        if self.heartbeat is not None:
            return self.heartbeat
        return await self.wait_message("HEARTBEAT", timeout, self._is_autopilot)

    async def command(
        self, command: int, *params: float, retries: int = 3, timeout: float = 1.0
    ) -> int:
        """Send COMMAND_LONG and return the MAV_RESULT of its COMMAND_ACK; RESULT_TIMEOUT if
        no ACK came after `retries` attempts of `timeout` s each (confirmation counts up)."""
        if self.target_system is None:
            return RESULT_TIMEOUT
        values = [*params, *([0.0] * (7 - len(params)))]
        for attempt in range(retries):
            waiter = self.expect("COMMAND_ACK", lambda m: m.command == command)
            self.send(
                self.mav.command_long_encode(
                    self.target_system, mavlink.MAV_COMP_ID_AUTOPILOT1, command, attempt, *values
                )
            )
            ack = await self.wait_expected(waiter, timeout)
            if ack is not None and ack.result != mavlink.MAV_RESULT_IN_PROGRESS:
                return int(ack.result)
        return RESULT_TIMEOUT
