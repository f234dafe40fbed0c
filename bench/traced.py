"""The `swarm` command line with timestamp logging on the observation -> setpoint path.

Run: `python -m bench.traced OUT.npz emulate|gcs|agent ARGS...` - exactly `swarm ARGS...`
(same parser, same code), except that the emulator, the ground station and the agents are
subclasses of the product classes that note, on the shared host clock (`time.time()`, s), where
each camera report and each setpoint is. The notes are kept in memory and written to OUT.npz
(one float array per kind) when the command returns, and whenever it gets SIGUSR1.

Kinds, one row per event (vehicle indices as the product numbers them; agent id = index + 1
with `swarm agent --all`):

    cam_tx   emulator   index, lat, lon (degE7), t    CAMERA_TRACKING_GEO_STATUS written
    sp_rx    emulator   index, k, vx, t               k-th SET_POSITION_TARGET_LOCAL_NED parsed
    obs_tx   agent      id, lat, lon, seq, t          camera report received, Observation seq
                                                      published
    cmd_rx   agent      id, command seq, t            formation command accepted
    sp_tx    agent      id, k, command seq, vx, t     k-th setpoint its outbox accepted (the
                                                      emulator's k-th if none is lost after),
                                                      computed from that command seq (-1: not
                                                      flying the formation)
    errors   agent      id, send errors, setpoints queued   at the end
    obs_rx   gcs        observer, seq, t, command seq  observation fused, first command after it
    cmd_tx   gcs        command seq, t                 formation command published
    gc       any        generation, t, pause (s)       a garbage collection of the process
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from itertools import count
from typing import Any, ClassVar

import numpy as np

import gcs.station
import sim_vehicle.emulate_command
import vehicle_link.agent
import vehicle_link.agent_command
from gcs import cli
from gcs.station import GroundStation
from sim_vehicle.emulator import Emulator
from sim_vehicle.transport import Link
from vehicle_link.agent import Agent
from vehicle_link.bus.schema import FormationCommand, Observation
from vehicle_link.mavlink_io import MavlinkLink

CAMERA = "CAMERA_TRACKING_GEO_STATUS"
SETPOINT = "SET_POSITION_TARGET_LOCAL_NED"

_notes: defaultdict[str, list[tuple[float, ...]]] = defaultdict(list)


def note(kind: str, *values: float) -> None:
    _notes[kind].append(values)


_gc_start = [0.0]  # s, when the running collection began


def _on_gc(phase: str, info: dict[str, int]) -> None:
    """gc.callbacks: note each collection's generation, start and pause."""
    if phase == "start":
        _gc_start[0] = time.time()
    else:
        note("gc", info["generation"], _gc_start[0], time.time() - _gc_start[0])


def save(path: str) -> None:
    """Write the notes so far to path (.npz), atomically (a reader never sees half a file)."""
    arrays: dict[str, Any] = {kind: np.array(rows, dtype=float) for kind, rows in _notes.items()}
    partial = f"{path}.partial.npz"
    np.savez(partial, **arrays)
    os.replace(partial, path)


class TracedEmulator(Emulator):
    def _send(self, i: int, msgs: list[Any]) -> None:
        super()._send(i, msgs)
        if i < len(self.endpoints) and self.endpoints[i].links:
            now = time.time()
            for msg in msgs:
                if msg.get_type() == CAMERA:
                    note("cam_tx", i, msg.lat, msg.lon, now)

    def _sink(self, i: int) -> Callable[[Link, list[Any]], None]:
        inner, index = super()._sink(i), count()

        def receive(link: Link, msgs: list[Any]) -> None:
            now = time.time()
            for msg in msgs:
                if msg.get_type() == SETPOINT:
                    note("sp_rx", i, next(index), msg.vx, now)
            inner(link, msgs)

        return receive


class TracedLink(MavlinkLink):
    """Ranks the setpoints its outbox accepted, per vehicle link across reconnections
    (`rank` of the latest, -1 if it was dropped; `sent_at`, s, when it was queued; its `vx`)."""

    _queued: ClassVar[dict[str, int]] = {}
    rank, sent_at, vx = -1, float("nan"), float("nan")

    def send(self, msg: Any) -> None:
        if msg.get_type() != SETPOINT:
            super().send(msg)
            return
        now, errors = time.time(), self.send_errors
        super().send(msg)
        if self.send_errors != errors:
            self.rank = -1
            return
        url = self.config.url
        self.rank, self.sent_at, self.vx = self._queued.get(url, 0), now, msg.vx
        self._queued[url] = self.rank + 1


class TracedAgent(Agent):
    def _on_camera(self, msg: Any) -> None:
        now, before = time.time(), self._seq
        super()._on_camera(msg)
        if self._seq != before:
            note("obs_tx", self.config.vehicle_id, msg.lat, msg.lon, self._seq, now)

    def on_command(self, command: FormationCommand) -> None:
        before = self.command
        super().on_command(command)
        if self.command is not before:
            note("cmd_rx", self.config.vehicle_id, command.seq, time.time())

    def _send(self, v: Any, a: Any, at: Any) -> None:
        sent, link = self.setpoints_sent, self._link
        super()._send(v, a, at)
        if self.setpoints_sent != sent and isinstance(link, TracedLink) and link.rank >= 0:
            formation = self.command is not None and self.status == "flying"
            used = self.command.seq if formation and self.command is not None else -1
            note("sp_tx", self.config.vehicle_id, link.rank, used, link.vx, link.sent_at)

    async def run(self, stop: Any) -> None:
        try:
            await super().run(stop)
        finally:
            link = self._link
            errors = link.send_errors if link is not None else -1
            queued = TracedLink._queued.get(link.config.url, 0) if link is not None else 0
            note("errors", self.config.vehicle_id, errors, queued)


class TracedStation(GroundStation):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._fused: list[tuple[int, int, float]] = []

    def _on_observation(self, key: str, obs: Observation) -> None:
        now = time.time()
        super()._on_observation(key, obs)
        self._fused.append((obs.observer, obs.seq, now))

    def step(self) -> FormationCommand:
        command = super().step()
        note("cmd_tx", command.seq, time.time())
        for observer, seq, t in self._fused:
            note("obs_rx", observer, seq, t, command.seq)
        self._fused.clear()
        return command


def main() -> int:
    out, argv = sys.argv[1], sys.argv[2:]
    sim_vehicle.emulate_command.Emulator = TracedEmulator  # type: ignore[attr-defined]
    vehicle_link.agent_command.Agent = TracedAgent  # type: ignore[attr-defined]
    vehicle_link.agent.MavlinkLink = TracedLink  # type: ignore[attr-defined]
    # The ground station's command imports its station when it runs: patch where it looks.
    gcs.station.GroundStation = TracedStation  # type: ignore[misc]
    # SIGUSR1 writes the notes so far: the benchmark reads them without waiting for the end.
    signal.signal(signal.SIGUSR1, lambda _sig, _frame: save(out))
    gc.callbacks.append(_on_gc)
    try:
        return cli.main(argv)
    finally:
        save(out)


if __name__ == "__main__":
    sys.exit(main())
