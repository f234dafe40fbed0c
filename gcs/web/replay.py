"""A flight folder played back in the web console: `swarm replay FOLDER --web [HOST:]PORT`.

`FlightSource.snapshot_at(t)` rebuilds, from the folder's bus log, the `StationSnapshot`
the ground station had at bus time t (UTC s), and `frame(t)` is the live page's frame of
it (`gcs.web.frames.frame`): the page draws a replay exactly as it drew the flight. The
page drives the time itself (its slider, play and speed) and asks for `/api/frame?t=T`.

At time t: each vehicle's latest state stamped at or before t; the vehicles whose
presence token was alive (the log's presence lines); the members, leader and centre of
the latest formation command; the latest published estimate (its last fusion: the latest
observation that had arrived by then); the latest status events and the drops so far;
the command rate over the last RATE_WINDOW commands; the truth interpolated at t when the
folder has the emulator's log. Not in the log, so not shown: the guidance mode (said as
NOT_LOGGED) and the configured command rate (the default, 10 Hz, is assumed).
"""

from __future__ import annotations

import asyncio
import math
from bisect import bisect_right
from collections import Counter, deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from estimator import Estimate, TrackStatus
from gcs.flight import read_flight
from gcs.recording import BUS_LOG
from gcs.station import EVENTS_KEPT, RATE_WINDOW, StationConfig, StationSnapshot
from gcs.web.address import WebAddress
from gcs.web.frames import frame, layout
from gcs.web.truth import TruthFrame
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand, StatusEvent, TargetEstimate, VehicleState
from vehicle_link.flight_log import read_jsonl
from vehicle_link.stop_signals import stop_event

NOT_LOGGED = "not logged"
Json = dict[str, Any]
T = TypeVar("T", VehicleState, FormationCommand, TargetEstimate, StatusEvent)


def _upto(items: Sequence[T], times: Sequence[float], t: float) -> Sequence[T]:
    """The items (sorted by time) stamped at or before t."""
    return items[: bisect_right(times, t)]


def _sorted(items: Sequence[T]) -> tuple[list[T], list[float]]:
    ordered = sorted(items, key=lambda m: m.t)
    return ordered, [m.t for m in ordered]


class FlightSource:
    """The frames of a flight folder at any bus time (FlightLogError for a folder that is
    not one)."""

    def __init__(self, folder: Path, update_hz: float) -> None:
        flight = read_flight(folder)
        self.folder, self.scenario, self.update_hz = folder, flight.scenario, update_hz
        self.truth = flight.truth
        self.states = {vid: _sorted(s) for vid, s in flight.states.items() if s}
        self.commands, self.command_times = _sorted(flight.commands)
        self.estimates, self.estimate_times = _sorted(flight.estimates)
        self.events, self.event_times = _sorted(flight.events)
        self.arrivals = sorted(rx for rx, _ in flight.observations)
        self.presence: list[tuple[float, int, bool]] = []
        self.drops: list[tuple[float, str, str]] = []
        lines, _ = read_jsonl(folder / BUS_LOG)
        for line in lines:
            rx, key = line.get("rx"), str(line.get("key", ""))
            if not isinstance(rx, int | float):
                continue
            vid = keys.vehicle_id_of(key)
            if "presence" in line and vid is not None and "/presence/" in key:
                self.presence.append((float(rx), vid, bool(line["presence"])))
            elif "dropped" in line:
                self.drops.append((float(rx), key, str(line["dropped"])))
        self.presence.sort()
        self.drops.sort()
        stamps = [*self.command_times, *(times[-1] for _, times in self.states.values())]
        firsts = [*self.command_times[:1], *(times[0] for _, times in self.states.values())]
        if not stamps:
            raise ValueError(f"{folder}: the bus log holds no state and no formation command")
        self.start, self.end = min(firsts), max(stamps)

    def layout(self) -> Json:
        return {
            **layout(self.scenario, self.update_hz),
            "replay": {"start": self.start, "end": self.end, "folder": self.folder.name},
        }

    def frame(self, t: float | None = None) -> Json:
        """The page's frame at bus time t (clamped to the flight; None: its start)."""
        at = self.start if t is None else min(max(t, self.start), self.end)
        return frame(self.snapshot_at(at), self.scenario.origin, self.truth_at(at))

    def truth_at(self, t: float) -> TruthFrame | None:
        if self.truth is None or not self.truth.utc[0] <= t <= self.truth.utc[-1]:
            return None
        p, v = self.truth.target_at(np.array([t]))
        return TruthFrame(t, (tuple(p[0].tolist()),), (tuple(v[0].tolist()),))

    def _estimate_at(self, t: float) -> Estimate | None:
        published = _upto(self.estimates, self.estimate_times, t)
        if not published:
            return None
        e = published[-1]
        fused = bisect_right(self.arrivals, e.t)
        t_update = self.arrivals[fused - 1] if fused else math.nan
        cov = np.array(e.cov, dtype=float).reshape(4, 4)
        return Estimate(t, np.array(e.x), cov, TrackStatus(e.status), t_update)

    def snapshot_at(self, t: float) -> StationSnapshot:
        """What the ground station knew at bus time t (module doc)."""
        s = self.scenario
        states = []
        for vid in sorted(self.states):
            heard = _upto(*self.states[vid], t)
            if heard:
                states.append(heard[-1])
        alive: dict[int, bool] = {}
        for rx, vid, up in self.presence:
            if rx > t:
                break
            alive[vid] = up
        commands = _upto(self.commands, self.command_times, t)
        last = commands[-1] if commands else None
        recent = [c.t for c in commands[-RATE_WINDOW:]]
        span = recent[-1] - recent[0] if len(recent) >= 2 else 0.0
        drops = Counter((key, reason) for rx, key, reason in self.drops if rx <= t)
        return StationSnapshot(
            t=t,
            mission=s.name,
            states=tuple(states),
            present=frozenset(vid for vid, up in alive.items() if up),
            members=last.members if last is not None else (),
            leader=last.leader if last is not None else None,
            centre=last.centre if last is not None else s.formation.centre_start,
            r_a=s.laws.r_a,
            r_d=s.guidance.r_d,
            estimate=self._estimate_at(t),
            guidance=NOT_LOGGED,
            search_radius=None,
            commands_sent=len(commands),
            command_rate=(len(recent) - 1) / span if span > 0 else 0.0,
            rate=StationConfig.rate,
            drops=tuple(sorted(drops.items())),
            events=tuple(deque(_upto(self.events, self.event_times, t), maxlen=EVENTS_KEPT)),
        )


async def _serve(source: FlightSource, address: WebAddress) -> None:
    from gcs.web.server import WebConsole  # aiohttp: loaded to serve only

    console = WebConsole(source, address)
    url = await console.start()
    print(f"swarm replay: {source.folder} on {url} (Ctrl-C stops)", flush=True)
    await console.run(stop_event())


def serve_replay(folder: Path, address: WebAddress, update_hz: float) -> None:
    """Serve the flight folder's replay page until SIGINT or SIGTERM."""
    asyncio.run(_serve(FlightSource(folder, update_hz), address))
