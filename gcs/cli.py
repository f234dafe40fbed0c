"""The `swarm` command line.

Each subcommand lives in its own module (`COMMANDS`), with `add_arguments(parser)` and
`run(args) -> int`; only the module of the subcommand given is imported, so that `swarm
--help` and an agent or emulator process do not load what the others need (matplotlib,
scipy, the tracker).

Exit status: 0 success, 1 a run that failed, 2 bad input (scenario file, option value).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import sys
from collections.abc import Sequence

EXIT_BAD_INPUT = 2

#: subcommand -> (its module, its one-line help), in the order `swarm --help` lists them.
COMMANDS: dict[str, tuple[str, str]] = {
    "scenarios": ("gcs.scenarios_command", "list the built-in scenarios"),
    "check": ("gcs.check_command", "preflight: validate a mission file without flying"),
    "scale": ("gcs.scale_command", "write a mission for N vehicles, scaled from a scenario"),
    "sim": ("gcs.sim_command", "run a scenario headless, faster than real time"),
    "agent": ("vehicle_link.agent_command", "run one vehicle's agent, or every agent (--all)"),
    "gcs": ("gcs.gcs_command", "run the ground station (formation command) on the bus"),
    "action": ("gcs.action_command", "ask the agents for an action (take-off, land, ...)"),
    "emulate": (
        "sim_vehicle.emulate_command",
        "emulate N MAVLink vehicles (ArduPilot or PX4 SITL)",
    ),
    "camera": (
        "sim_vehicle.camera_command",
        "simulated tracking cameras on real autopilots (SITL)",
    ),
    "sitl": ("sim_vehicle.sitl_command", "run a mission's vehicles as real SITL autopilots"),
    "up": (
        "gcs.up_command",
        "fly a scenario end to end: emulator, agents and ground station on loopback",
    ),
    "replay": ("gcs.replay_command", "recompute the estimate and metrics of a flight"),
    "plot": ("gcs.plot", "draw the run figure of a flight or sim folder"),
    "doctor": (
        "vehicle_link.doctor_command",
        "preflight: check every vehicle link of a mission and the bus",
    ),
    "response": (
        "vehicle_link.response_command",
        "fly one vehicle's response manoeuvres and print what it measured",
    ),
    "router": ("vehicle_link.bus.router", "route the swarm bus between hosts (Zenoh router)"),
    "keys": ("gcs.keys_command", "make the fleet's signing keys and bus certificates"),
}


def _chosen(argv: Sequence[str]) -> str | None:
    """The subcommand argv names (its first word that is not an option), if it is one."""
    first = next((a for a in argv if not a.startswith("-")), None)
    return first if first in COMMANDS else None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with argv, only the subcommand it names gets its options (its module
    imported), without, every subcommand does."""
    parser = argparse.ArgumentParser(
        prog="swarm", description="Formation tracking of a ground target with MAVLink drones."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    wanted = set(COMMANDS) if argv is None else {_chosen(argv)}
    for name, (module_name, text) in COMMANDS.items():
        p = sub.add_parser(name, help=text)
        if name in wanted:
            module = importlib.import_module(module_name)
            module.add_arguments(p)
            if hasattr(module, "run"):
                p.set_defaults(func=module.run)
    return parser


def _version() -> str:
    """The installed distribution's version (the source tree's when not installed)."""
    try:
        return importlib.metadata.version("swarm-commander")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    from vehicle_link.errors import UsageError

    try:
        return int(args.func(args))
    except UsageError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("swarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
