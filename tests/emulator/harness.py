"""A socket-free bench for the protocol core: real MAVLink bytes in, decoded replies out."""

from __future__ import annotations

from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as dialect

from sim_vehicle.emulator import Emulator, EmulatorConfig
from sim_vehicle.vehicle import VehicleOptions

GCS_SYS, GCS_COMP = 255, 190
M = dialect
VEL_MASK = 0b110111000111  # velocity only: position, acceleration, yaw, yaw rate ignored
POS_MASK = 0b110111111000  # position only
ACC_MASK = 0b110000111111  # acceleration only
VEL_ACC_MASK = 0b110000000111  # velocity + acceleration


class Bench:
    """An emulator that is never started: messages go straight to `Vehicle.handle`."""

    def __init__(
        self, flavour: str = "ardupilot", count: int = 2, ready: float = 1.0, **config: Any
    ) -> None:
        self.em = Emulator(
            EmulatorConfig(
                count=count, flavour=flavour, base_port=0, vehicle=VehicleOptions(ready), **config
            )
        )
        self.fleet = self.em.fleet
        self.gcs = dialect.MAVLink(None, GCS_SYS, GCS_COMP)
        self.sent: list[Any] = []

    def send(self, i: int, msg: Any) -> list[Any]:
        """Encode msg as the GCS, decode it as the vehicle would, return decoded replies."""
        parser = dialect.MAVLink(None)
        decoded = parser.parse_buffer(msg.pack(self.gcs))
        assert decoded is not None and len(decoded) == 1
        replies = self.em.vehicles[i].handle(decoded[0], self.fleet.t)
        vehicle_mav = dialect.MAVLink(None, self.em.vehicles[i].sysid, 1)
        back = dialect.MAVLink(None)
        return [back.parse_buffer(r.pack(vehicle_mav))[0] for r in replies]

    def command(self, i: int, cmd: int, *params: float, sysid: int | None = None) -> int:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        target = self.em.vehicles[i].sysid if sysid is None else sysid
        replies = self.send(i, self.gcs.command_long_encode(target, 1, cmd, 0, *p))
        acks = [r for r in replies if r.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1, replies
        ack = acks[0]
        assert (ack.command, ack.target_system, ack.target_component) == (cmd, GCS_SYS, GCS_COMP)
        return int(ack.result)

    def local(
        self,
        i: int,
        mask: int,
        pos: tuple[float, float, float] = (0, 0, 0),
        vel: tuple[float, float, float] = (0, 0, 0),
        acc: tuple[float, float, float] = (0, 0, 0),
        frame: int = 1,
        yaw: float = 0.0,
        sysid: int | None = None,
    ) -> None:
        target = self.em.vehicles[i].sysid if sysid is None else sysid
        self.send(
            i,
            self.gcs.set_position_target_local_ned_encode(
                0, target, 1, frame, mask, *pos, *vel, *acc, yaw, 0.0
            ),
        )

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / self.fleet.dt)):
            self.em.tick()

    def run_until(self, cond: Any, limit: float) -> float:
        """Step until cond() holds; return the simulated time it took (fails past limit)."""
        t0 = self.fleet.t
        while not cond():
            assert self.fleet.t - t0 < limit, "condition not reached in simulated time"
            self.em.tick()
        return self.fleet.t - t0

    def airborne(self, i: int, alt: float = 5.0) -> None:
        """ArduPilot: GUIDED, arm, take off to alt and wait until there."""
        self.run_until(lambda: self.em.vehicles[i].ready(self.fleet.t), 10)
        assert self.command(i, 176, 1, 4) == 0
        assert self.command(i, 400, 1) == 0
        assert self.command(i, 22, 0, 0, 0, 0, 0, 0, alt) == 0
        self.run_until(lambda: not self.em.vehicles[i].taking_off, 30)

    def height(self, i: int) -> float:
        return float(self.fleet.p[i, 2] - self.fleet.home[i, 2])

    def speed(self, i: int) -> float:
        return float(np.linalg.norm(self.fleet.v[i]))
