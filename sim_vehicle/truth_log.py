"""The emulator's ground truth as a flight log (JSON Lines, see vehicle_link.flight_log).

A header line {"log": "truth", "rate": Hz, "speedup": x}, then one line per frame at `rate`
Hz of simulated time:

    t          simulated time, s since the emulator started
    utc        bus clock (UTC s) when the frame was taken, to align with the bus log
    targets    [[x, y, z], ...] target positions, mission frame ENU, m
    targets_v  [[vx, vy, vz], ...] target velocities, ENU, m/s
    vehicles   [[x, y, z], ...] true vehicle positions (vehicle i = row i), ENU, m

and event lines {"event": NAME, "t": s, "utc": s}: "targets-start" when the targets'
scenario clock starts (the emulator can hold them until every vehicle is airborne).
"""

from __future__ import annotations

from pathlib import Path

from sim_vehicle.fleet import Fleet
from sim_vehicle.world import World
from vehicle_link.bus.schema import bus_clock
from vehicle_link.flight_log import JsonlWriter


class TruthLog:
    """Writes the truth frames due; `tick(t)` after each physics step."""

    def __init__(self, path: Path, rate: float, speedup: float) -> None:
        if not rate > 0:
            raise ValueError(f"truth_rate: must be > 0 Hz, got {rate!r}")
        self.period = 1.0 / rate
        self.writer = JsonlWriter(path)
        self.writer.write({"log": "truth", "rate": rate, "speedup": speedup})
        self._next = 0.0

    def tick(self, fleet: Fleet, world: World) -> None:
        t = fleet.t
        if t < self._next:
            return
        self._next = max(self._next + self.period, t)
        pos, vel = world.truth(t)
        self.writer.write(
            {
                "t": t,
                "utc": bus_clock(),
                "targets": pos.tolist(),
                "targets_v": vel.tolist(),
                "vehicles": fleet.p.tolist(),
            }
        )

    def event(self, name: str, t: float) -> None:
        self.writer.write({"event": name, "t": t, "utc": bus_clock()})

    def close(self) -> None:
        self.writer.close()
