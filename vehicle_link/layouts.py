"""Where each autopilot's vehicles answer MAVLink on one host: the SITL port layouts, which
the emulator serves too, so that the same connection strings reach either.

Vehicle i (0-based) of a layout answers on base_port + stride·i: ArduPilot SITL instance i
serves TCP on 5760 + 10 i (its SERIAL0); PX4 SITL instance i sends its onboard link to UDP
14540 + i, where the agent listens.
"""

from __future__ import annotations

from typing import NamedTuple


class PortLayout(NamedTuple):
    """url: the agent's connection string with a {port} field; base_port: vehicle 0's
    port; stride: the ports between two vehicles."""

    url: str
    base_port: int
    stride: int

    def port(self, i: int, base: int | None = None) -> int:
        """Vehicle i's port, from base (default: the layout's base_port)."""
        return (self.base_port if base is None else base) + self.stride * i


LAYOUTS = {
    "ardupilot": PortLayout("tcp:127.0.0.1:{port}", 5760, 10),
    "px4": PortLayout("udpin:127.0.0.1:{port}", 14540, 1),
}

#: What `swarm up` can fly (`--vehicles`): the emulator, or these SITL autopilots, each
#: named for the autopilot whose layout its agents use.
SITL_AUTOPILOT = {"ardupilot-sitl": "ardupilot", "px4-sitl": "px4"}
VEHICLES = ("emulator", *SITL_AUTOPILOT)
