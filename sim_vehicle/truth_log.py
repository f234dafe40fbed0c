"""The ground truth of a run as a flight log (JSON Lines, see vehicle_link.flight_log).

A header line {"log": "truth", "rate": Hz, "speedup": x, "vehicle_source": SOURCE}, then
one line per frame at `rate` Hz of simulated time:

    t          simulated time, s since the writer (emulator or camera) started
    utc        bus clock (UTC s) when the frame was taken, to align with the bus log
    targets    [[x, y, z], ...] target positions, mission frame ENU, m
    targets_v  [[vx, vy, vz], ...] target velocities, ENU, m/s
    vehicles   [[x, y, z], ...] vehicle positions (vehicle i = row i), ENU, m; null for a
               vehicle whose position is not known

SOURCE says what the vehicle rows are: "emulated" (the emulator's true positions) or
"reported" (the positions real autopilots report, as `swarm camera` receives them). Event
lines {"event": NAME, "t": s, "utc": s}: "targets-start" when the targets' scenario clock
starts (the writer can hold them until every vehicle is airborne).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from sim_vehicle.dynamics import Array
from sim_vehicle.world import World
from vehicle_link.bus.schema import bus_clock
from vehicle_link.flight_log import JsonlWriter


class TruthLog:
    """Writes the truth frames due; `tick(t, p, world)` after each step."""

    def __init__(
        self,
        path: Path,
        rate: float,
        speedup: float,
        vehicles: Literal["emulated", "reported"] = "emulated",
    ) -> None:
        if not rate > 0:
            raise ValueError(f"truth_rate: must be > 0 Hz, got {rate!r}")
        self.period = 1.0 / rate
        self.writer = JsonlWriter(path)
        self.writer.write(
            {"log": "truth", "rate": rate, "speedup": speedup, "vehicle_source": vehicles}
        )
        self._next = 0.0

    def tick(self, t: float, p: Array, world: World) -> None:
        """The frame due at time t (s), with the vehicles at p (N, 3), ENU m (rows that are
        not finite: unknown)."""
        if t < self._next:
            return
        self._next = max(self._next + self.period, t)
        pos, vel = world.truth(t)
        vehicles: list[list[float] | None] = p.tolist()
        for i in np.flatnonzero(~np.isfinite(p).all(axis=1)):
            vehicles[i] = None
        self.writer.write(
            {
                "t": t,
                "utc": bus_clock(),
                "targets": pos.tolist(),
                "targets_v": vel.tolist(),
                "vehicles": vehicles,
            }
        )

    def event(self, name: str, t: float) -> None:
        self.writer.write({"event": name, "t": t, "utc": bus_clock()})

    def close(self) -> None:
        self.writer.close()
