"""Shared parts of the fault tests: scenario files derived from a built-in one, the system
started piece by piece as separate processes on loopback, a bus watcher with a blocking
API, the emulator's truth log, and the checks made after every run.

Topology (Zenoh peers do not route for each other): the ground station listens on its
endpoint, the watcher on its own; the agents connect to both, the ground station connects to
the watcher, so the watcher hears every state, status, command and estimate, and what it
puts reaches the ground station and every agent directly. Vehicle i of the emulator is at
tcp:127.0.0.1:BASE+10·i (the ArduPilot layout).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, TypeVar

import msgpack
import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.flight import Flight, read_flight
from tests.procs import Child, Group, processes, swarm
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    MAX_PAYLOAD,
    BusDecodeError,
    FormationCommand,
    StatusEvent,
    TargetEstimate,
    VehicleState,
    bus_clock,
    decode_any,
    encode,
)
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.flight_log import read_jsonl
from vehicle_link.laws.formation import thomson_ratio
from vehicle_link.loopback import free_port_block, zenoh_endpoint
from vehicle_link.mission.derive import derive_scenario as derived_scenario
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import Scenario

T = TypeVar("T")
STRIDE = 10  # ArduPilot layout: vehicle i on BASE + 10·i
#: Seconds a formation must stay formed (members and Thomson ratio) to count as formed.
HOLD = 3.0
#: Thomson ratio of a formed formation. Its paper-1 orbit flies 1.000-1.001 on a quiet
#: machine and 1.005-1.015 on a loaded one (the agents' ticks late, behind a moving centre),
#: a formation still forming 1.05 and more (measured with a PX4 SITL flight alongside).
RATIO_MAX = 1.02
#: A Thomson ratio above this: the formation broke up (one still forming passes 1.05).
RATIO_BROKEN = 1.05
#: Seconds allowed for the first take-off and formation (5 vehicles on a loaded machine).
FORM_TIMEOUT = 100.0
#: Seconds a process gets to start listening (imports on a loaded machine).
START_TIMEOUT = 60.0
#: An estimate older than this (s) does not count as the current one.
ESTIMATE_AGE = 0.5
#: m: |r - r_d| of the commanded centre around the estimate (the estimate's noise included).
ORBIT_TOL = 0.3
#: m/s: a true speed below this is a vehicle holding still.
STILL = 0.1
#: A log line of an unhandled exception (also one caught by asyncio in a callback).
CRASH = re.compile(r"Traceback|Exception in callback|Task exception was never retrieved")
#: Seconds between two looks at what the watcher collected while waiting.
POLL = 0.2


# --- scenario files ----------------------------------------------------------------------
def five_vehicles(folder: Path) -> tuple[Path, Scenario]:
    """paper-1 with a fifth vehicle (the double tetrahedron), and a 5 s staging timeout:
    where the fifth starts later, the first four do not wait the default 30 s for it."""

    def edit(d: dict[str, Any]) -> None:
        d["vehicles"].append({"position": [0.0, 1.0, 10.2]})
        d["formation"]["stage_timeout"] = 5.0

    return derived_scenario(folder, "faults-five", edit)


# --- the bus watcher ---------------------------------------------------------------------
@dataclass(frozen=True)
class Sample:
    """One formation command as the watcher saw it. ratio: Thomson ratio of the members'
    reported positions (carried to the command time with their velocities) around the
    commanded centre, None unless every member has a state younger than 1 s; r: horizontal
    distance of the centre to the current estimate, target its (x, y) and status its track
    status (None without an estimate younger than ESTIMATE_AGE)."""

    rx: float
    command: FormationCommand
    ratio: float | None
    r: float | None
    target: tuple[float, float] | None
    status: str | None

    @property
    def t(self) -> float:
        return self.command.t

    @property
    def members(self) -> tuple[int, ...]:
        return self.command.members


def _sample(
    rx: float,
    command: FormationCommand,
    states: dict[int, VehicleState],
    estimate: tuple[float, TargetEstimate] | None,
) -> Sample:
    ratio = r = target = status = None
    members = [states.get(m) for m in command.members]
    fresh = [s for s in members if s is not None and abs(command.t - s.t) < 1.0]
    if command.members and len(fresh) == len(members):
        p = np.array([np.add(s.p, np.multiply(s.v, command.t - s.t)) for s in fresh])
        value = thomson_ratio(p, np.array(command.centre))
        ratio = None if value is None else float(value)
    if estimate is not None and rx - estimate[0] <= ESTIMATE_AGE:
        target = (estimate[1].x[0], estimate[1].x[1])
        r = float(np.hypot(command.centre[0] - target[0], command.centre[1] - target[1]))
        status = estimate[1].status
    return Sample(rx, command, ratio, r, target, status)


class Watcher:
    """A Zenoh peer in its own thread, listening on `endpoint`: keeps every formation command
    (as a Sample), target estimate and status event of one mission, in arrival order."""

    def __init__(self, mission: str, endpoint: str) -> None:
        self.mission, self.endpoint = mission, endpoint
        self.samples: list[Sample] = []
        self.estimates: list[tuple[float, TargetEstimate]] = []  # (rx, estimate)
        self.events: list[StatusEvent] = []
        self.states: dict[int, VehicleState] = {}
        self.lock = threading.RLock()
        self.changed = threading.Condition(self.lock)  # notified on every update
        self._bus: Bus | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=asyncio.run, args=(self._main(),), daemon=True)

    def _keep(self, update: Callable[[], None]) -> None:
        with self.changed:
            update()
            self.changed.notify_all()

    def _on_command(self, _key: str, command: FormationCommand) -> None:
        estimate = self.estimates[-1] if self.estimates else None
        sample = _sample(bus_clock(), command, self.states, estimate)
        self._keep(lambda: self.samples.append(sample))

    async def _main(self) -> None:
        self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
        m = self.mission
        async with Bus(BusConfig(listen=(self.endpoint,))) as bus:
            self._bus = bus
            bus.subscribe(
                keys.vehicle(m, "*", "state"),
                VehicleState,
                lambda _k, s: self._keep(lambda: self.states.__setitem__(s.id, s)),
            )
            bus.subscribe(
                keys.vehicle(m, "*", "status"),
                StatusEvent,
                lambda _k, e: self._keep(lambda: self.events.append(e)),
            )
            bus.subscribe(
                keys.target_estimate(m),
                TargetEstimate,
                lambda _k, e: self._keep(lambda: self.estimates.append((bus_clock(), e))),
            )
            bus.subscribe(keys.formation_command(m), FormationCommand, self._on_command)
            self._ready.set()
            await self._stop.wait()

    def start(self) -> None:
        self._thread.start()
        if not self._ready.wait(START_TIMEOUT):
            raise AssertionError(f"the watcher's bus did not open on {self.endpoint}")

    def close(self) -> None:
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=15)

    def put_raw(self, key: str, payload: bytes) -> None:
        assert self._bus is not None
        self._bus.put_raw(key, payload)

    def since(self, t: float) -> list[Sample]:
        with self.lock:
            return [s for s in self.samples if s.rx >= t]

    def describe(self, since: float) -> str:
        """One line on the commands since `since`: how many, their members, the Thomson
        ratio's quantiles and the share within RATIO_MAX (why a wait on them timed out)."""
        samples = self.since(since)
        ratios = np.array([s.ratio for s in samples if s.ratio is not None])
        members = sorted({s.members for s in samples})
        if not ratios.size:
            return f"{len(samples)} commands since, members {members}, no Thomson ratio"
        q = np.quantile(ratios, [0.0, 0.5, 0.9, 1.0])
        within = float(np.mean(ratios <= RATIO_MAX))
        return (
            f"{len(samples)} commands since, members {members}, Thomson ratio min / median "
            f"/ p90 / max {q[0]:.4f} / {q[1]:.4f} / {q[2]:.4f} / {q[3]:.4f}, "
            f"{within:.0%} within {RATIO_MAX}"
        )

    def estimates_since(self, t: float) -> list[tuple[float, TargetEstimate]]:
        with self.lock:
            return [(rx, e) for rx, e in self.estimates if rx >= t]

    def events_since(self, t: float, status: str | None = None) -> list[StatusEvent]:
        with self.lock:
            return [e for e in self.events if e.t >= t and status in (None, e.status)]

    def first_event(self, vid: int, status: str, since: float) -> StatusEvent | None:
        return next((e for e in self.events_since(since, status) if e.id == vid), None)

    def steady(self, since: float, ok: Callable[[Sample], bool], hold: float = HOLD) -> float:
        """The first command time after `since` from which every command passed `ok` for
        `hold` s (0.0: not yet)."""
        start: float | None = None
        for s in self.since(since):
            if not ok(s):
                start = None
            elif start is None:
                start = s.t
            elif s.t - start >= hold:
                return start
        return 0.0

    def formed_at(self, members: tuple[int, ...], since: float, hold: float = HOLD) -> float:
        """steady() of: exactly `members`, Thomson ratio <= RATIO_MAX."""
        return self.steady(since, lambda s: formed(s, members), hold)


def formed(s: Sample, members: tuple[int, ...]) -> bool:
    """A command with exactly `members`, their Thomson ratio <= RATIO_MAX."""
    return s.members == members and s.ratio is not None and s.ratio <= RATIO_MAX


# --- the system --------------------------------------------------------------------------
@dataclass
class Run:
    """One flight's processes, the watcher and the ports; `killed` children are expected to
    be dead, every other one alive until the end and to exit with 0 when interrupted."""

    folder: Path
    path: Path
    scenario: Scenario
    group: Group
    watcher: Watcher
    base: int
    gcs_endpoint: str = field(default_factory=zenoh_endpoint)
    killed: set[int] = field(default_factory=set)  # pids
    flights: list[Path] = field(default_factory=list)
    truths: list[Path] = field(default_factory=list)

    @property
    def mission(self) -> str:
        return self.scenario.name

    def port(self, vid: int) -> int:
        return self.base + STRIDE * (vid - 1)

    def emulator(self, *extra: str) -> Child:
        """`swarm emulate` of every vehicle of the scenario, writing a new truth log."""
        self.truths.append(self.folder / f"truth-{len(self.truths) + 1}.jsonl")
        child = self.group.start(
            swarm(
                "emulate", "--scenario", str(self.path), "--base-port", str(self.base),
                "--truth-log", str(self.truths[-1]), *extra,
            )
        )  # fmt: skip
        child.wait_for_match(r"^emulating", START_TIMEOUT)
        return child

    def gcs(self) -> Child:
        """`swarm gcs --headless` on the ground station's endpoint, into a new flight folder."""
        self.flights.append(self.folder / f"flight-{len(self.flights) + 1}")
        child = self.group.start(
            swarm(
                "gcs", "--mission", str(self.path), "--headless",
                "--record", str(self.flights[-1]), "--zenoh-listen", self.gcs_endpoint,
                "--zenoh-connect", self.watcher.endpoint,
            )
        )  # fmt: skip
        child.wait_for_match(r"on the bus, listening on", START_TIMEOUT, stream="stderr")
        return child

    def _agent(self, *args: str) -> Child:
        return self.group.start(
            swarm(
                "agent", "--mission", str(self.path), *args,
                "--zenoh-connect", self.gcs_endpoint, "--zenoh-connect", self.watcher.endpoint,
            )
        )  # fmt: skip

    def agents(self, count: int | None = None) -> Child:
        """`swarm agent --all` for the first `count` vehicles (default all), one process."""
        n = self.scenario.n_vehicles if count is None else count
        return self._agent("--all", "--base-port", str(self.base), "--count", str(n))

    def agent(self, vid: int) -> Child:
        """`swarm agent --id VID --mavlink tcp:...`, one process for one vehicle."""
        return self._agent("--id", str(vid), "--mavlink", f"tcp:127.0.0.1:{self.port(vid)}")

    def kill(self, child: Child) -> float:
        """SIGKILL; the bus time just before it."""
        t = bus_clock()
        child.popen.kill()
        child.popen.wait(timeout=10)
        self.killed.add(child.popen.pid)
        return t

    def wait(self, test: Callable[[], T | None], timeout: float, what: str) -> T:
        """The first true value of test(), re-evaluated on each watcher update; AssertionError
        if a process that should be running dies or `timeout` s pass first."""
        deadline = time.monotonic() + timeout
        while True:
            for child in self.group:
                if child.popen.pid not in self.killed and not child.alive():
                    raise AssertionError(f"{what}: a process died\n{child.tail()}")
            with self.watcher.changed:
                value = test()
                if value:
                    return value
                if time.monotonic() > deadline:
                    raise AssertionError(
                        f"{what}: not within {timeout:g} s; "
                        f"{self.watcher.describe(bus_clock() - timeout)}\n{self._tails()}"
                    )
                # woken by the watcher's next update; at most POLL s to re-check the children
                self.watcher.changed.wait(POLL)

    def _tails(self, n: int = 8) -> str:
        """The last `n` stderr lines of every child (what a timed-out wait reports)."""
        return "\n".join(child.tail(n) for child in self.group)

    def formed(self, members: tuple[int, ...], since: float, timeout: float, what: str) -> float:
        """Wait until the formation of `members` is formed after `since`; its start time."""
        return self.wait(lambda: self.watcher.formed_at(members, since), timeout, what)

    def orbiting(self, members: tuple[int, ...], since: float, timeout: float) -> float:
        """Wait until `members` are formed and the commanded centre orbits the estimate at
        r_d (within ORBIT_TOL) for HOLD s after `since`; the start of that."""
        r_d = self.scenario.guidance.r_d

        def ok(s: Sample) -> bool:
            return formed(s, members) and s.r is not None and abs(s.r - r_d) < ORBIT_TOL

        return self.wait(lambda: self.watcher.steady(since, ok), timeout, "orbit at r_d")

    def each(
        self, ids: tuple[int, ...], status: str, since: float, timeout: float
    ) -> list[StatusEvent]:
        """Wait for a `status` event of every vehicle in `ids` after `since`; their first."""

        def every() -> list[StatusEvent]:
            events = [self.watcher.first_event(vid, status, since) for vid in ids]
            return [e for e in events if e is not None] if all(events) else []

        return self.wait(every, timeout, f"every vehicle {status}")


@contextmanager
def swarm_run(folder: Path, path: Path) -> Iterator[Run]:
    """The watcher and an empty process group for one scenario file. On a normal exit every
    child is interrupted and reaped, then checked: killed ones died of SIGKILL, every other
    one exited with 0, none is left running."""
    scenario = load_scenario(path)
    watcher = Watcher(scenario.name, zenoh_endpoint())
    watcher.start()
    try:
        with processes() as group:
            run = Run(folder, path, scenario, group, watcher, free_port_block(8, STRIDE))
            yield run
        for child in group:
            expected = -9 if child.popen.pid in run.killed else 0
            assert child.returncode == expected, f"exit {child.returncode}\n{child.tail()}"
            errors = [line for line in child.stderr if CRASH.search(line)]
            assert not errors, f"{child.tail()}\n{errors[:5]}"
    finally:
        watcher.close()


# --- after the run -----------------------------------------------------------------------
def check_flight(folder: Path, scenario: Scenario) -> Flight:
    """The flight folder parses and holds commands, estimates and every vehicle's states."""
    flight = read_flight(folder)
    assert flight.commands, f"{folder}: no formation command logged"
    assert flight.estimates, f"{folder}: no target estimate logged"
    missing = set(range(1, scenario.n_vehicles + 1)) - set(flight.states)
    assert not missing, f"{folder}: no states of vehicles {sorted(missing)}"
    return flight


def _truth(path: Path) -> list[dict[str, Any]]:
    return read_jsonl(path)[0] if path.exists() else []


def targets_start(path: Path) -> float:
    """Bus time the emulator started the targets (its truth log), 0.0 if not yet."""
    return next((float(x["utc"]) for x in _truth(path) if x.get("event") == "targets-start"), 0.0)


def still_from(path: Path, row: int, since: float, span: float) -> float:
    """The first truth frame after bus time `since` from which vehicle `row`'s true speed
    (from successive frames, simulated time) stays below STILL for `span` s; 0.0 if the log
    does not show that yet."""
    frames = [x for x in _truth(path) if "vehicles" in x and x["utc"] >= since]
    if len(frames) < 2:
        return 0.0
    utc = np.array([f["utc"] for f in frames], dtype=float)
    t = np.array([f["t"] for f in frames], dtype=float)
    p = np.array([f["vehicles"][row] for f in frames], dtype=float)
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.maximum(np.diff(t), 1e-9)
    still = np.append(v < STILL, True)
    for i in np.flatnonzero(still):
        upto = utc <= utc[i] + span
        if utc[-1] - utc[i] >= span and still[i:][upto[i:]].all():
            return float(utc[i])
    return 0.0


def log_time(line: str) -> float:
    """The bus time of a process's log line (it starts with the local asctime)."""
    stamp = datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f")
    return stamp.timestamp()


# --- malformed input ---------------------------------------------------------------------
def bus_garbage(mission: str, ids: tuple[int, ...]) -> list[tuple[str, bytes]]:
    """(key, payload) pairs, every payload one the bus schema rejects: random bytes, a
    truncated message, wrong version, not a map, unknown type, out-of-range fields, too
    large; on every key the agents and the ground station subscribe to (and a stranger's)."""
    rng = np.random.default_rng(6)
    state = VehicleState(
        id=1, t=bus_clock(), seq=1, p=(0.0, 0.0, 10.0), v=(0.0, 0.0, 0.0),
        autopilot="ardupilot", mode="GUIDED", armed=True, status="flying",
    )  # fmt: skip
    valid = encode(state)
    fields = msgpack.unpackb(valid)
    payloads = [
        *(rng.bytes(n) for n in (0, 1, 9, 120, 700)),
        valid[: len(valid) // 2],
        valid[:-1],
        msgpack.packb({**fields, "_schema": 2}),
        msgpack.packb([1, 2, 3]),
        msgpack.packb({**fields, "_type": "bogus"}),
        msgpack.packb({**fields, "p": [math.nan, 0.0, 0.0]}),
        msgpack.packb({**fields, "id": 0, "status": "dancing"}),
    ]
    topics = [
        *(keys.vehicle(mission, vid, t) for vid in (*ids, 999) for t in keys.VEHICLE_TOPICS),
        keys.formation_command(mission),
        keys.action(mission),
        keys.target_estimate(mission),
    ]
    out = [(key, bytes(payload)) for key in topics for payload in payloads]
    out.append((keys.formation_command(mission), b"\x00" * (MAX_PAYLOAD + 1)))
    for _key, payload in out:
        try:
            decode_any(payload)
        except BusDecodeError:
            continue
        raise AssertionError(f"not malformed: {payload!r}")
    return out


def mavlink_garbage(rng: np.random.Generator) -> bytes:
    """Bytes no MAVLink parser may accept as a frame: random bytes without frame starts,
    frames with a bad CRC, a corrupted payload, cut short, an unknown incompatibility flag,
    a MAVLink 1 start on a version 2 body, an unknown message id."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    beat = bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav))
    target = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, 9, 9, -9, 0, 0, 0, 0, 0
    )
    move = bytes(target.pack(mav))
    noise = rng.integers(0, 256, 300, dtype=np.uint8)
    noise[(noise == 0xFD) | (noise == 0xFE)] = 0
    return b"".join(
        (
            noise.tobytes(),
            beat[:-1] + bytes([beat[-1] ^ 0xFF]),
            move[:14] + bytes([move[14] ^ 0x55]) + move[15:],
            move[:11],
            beat[:2] + b"\x80" + beat[3:],
            b"\xfe" + beat[1:],
            beat[:7] + b"\xff\xff\xff" + beat[10:],
            b"\xfd\xff" + bytes(20),
        )
    )


@dataclass
class Flood:
    """What a flood sent; errors_comm: the largest SYS_STATUS.errors_comm (the autopilot's
    count of bad input) heard on the flooding connections, None if no SYS_STATUS came."""

    rounds: int = 0
    bus: int = 0
    mavlink_bytes: int = 0
    errors_comm: int | None = None

    def heard(self, parser: mavlink.MAVLink, data: bytes) -> None:
        for msg in parser.parse_buffer(data) or ():
            if msg.get_type() == "SYS_STATUS":
                self.errors_comm = max(self.errors_comm or 0, int(msg.errors_comm))


def _flood_mavlink(ports: list[int], stop: threading.Event, sent: Flood) -> None:
    rng = np.random.default_rng(7)
    links = [socket.create_connection(("127.0.0.1", port), timeout=5) for port in ports]
    parsers = [mavlink.MAVLink(None) for _ in links]
    try:
        for link, parser in zip(links, parsers, strict=True):
            link.setblocking(False)
            parser.robust_parsing = True
        while not stop.is_set():
            for link, parser in zip(links, parsers, strict=True):
                with contextlib.suppress(BlockingIOError):
                    while data := link.recv(65536):  # the telemetry every client gets
                        sent.heard(parser, data)
                with contextlib.suppress(BlockingIOError):
                    sent.mavlink_bytes += link.send(mavlink_garbage(rng))
            stop.wait(0.05)  # pacing the flood
    finally:
        for link in links:
            link.close()


def flood(run: Run, ids: tuple[int, ...], seconds: float, rate: float = 4.0) -> Flood:
    """`seconds` s of bus garbage (every bus_garbage pair, `rate` times a second, from the
    watcher) and of MAVLink garbage on every vehicle's port (a second TCP client each)."""
    garbage, sent, stop = bus_garbage(run.mission, ids), Flood(), threading.Event()
    mav = threading.Thread(
        target=_flood_mavlink, args=([run.port(v) for v in ids], stop, sent), daemon=True
    )
    mav.start()
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for key, payload in garbage:
                run.watcher.put_raw(key, payload)
            sent.rounds += 1
            sent.bus += len(garbage)
            assert mav.is_alive(), "the MAVLink flood stopped"
            stop.wait(1.0 / rate)  # pacing the flood
    finally:
        stop.set()
        mav.join(timeout=10)
    return sent


def report(fault: str, **times: float) -> None:
    """Print what one fault measured (times in s, counts) as one line, for the fault table."""
    shown = (f"{k} {v}" if isinstance(v, int) else f"{k} {v:.2f}" for k, v in times.items())
    print(f"\nfault {fault}: " + ", ".join(shown))
