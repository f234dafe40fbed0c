"""The command-line options of the commands that address a mission's vehicles (`swarm
agent`, `swarm doctor`, `swarm emulate`): which vehicles, on a SITL port layout, and their
keys (one MAVLink signing key for every link, or each vehicle's own from a `swarm keys
init` folder, with its bus identity)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from vehicle_link.bus.options import bus_config_of
from vehicle_link.bus.tls import bus_security
from vehicle_link.bus.zenoh_io import BusConfig
from vehicle_link.errors import OptionError
from vehicle_link.fleet_secrets import fleet_keys
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mission.schema import Scenario
from vehicle_link.signing import read_key_file


def add_layout_arguments(p: argparse.ArgumentParser, when: str) -> None:
    """--layout, --base-port, --first, --count: the mission's vehicles on a SITL layout;
    `when` says when they apply (e.g. "with --all")."""
    p.add_argument(
        "--layout",
        choices=tuple(LAYOUTS),
        default="ardupilot",
        help=f"{when}: the emulator/SITL port layout to connect to",
    )
    p.add_argument("--base-port", type=int, help=f"{when}: first port of the layout")
    p.add_argument(
        "--first", type=int, default=0, help=f"{when}: first vehicle, 0-based scenario index"
    )
    p.add_argument("--count", type=int, help=f"{when}: number of vehicles (default: the rest)")


def layout_urls(args: argparse.Namespace, scenario: Scenario) -> list[tuple[int, str]]:
    """(bus id, connection string) of the vehicles chosen by add_layout_arguments' options."""
    template, default_port, stride = LAYOUTS[args.layout]
    base = args.base_port or default_port
    count = scenario.n_vehicles - args.first if args.count is None else args.count
    if not (args.first >= 0 and count >= 1 and args.first + count <= scenario.n_vehicles):
        raise OptionError(
            f"--first/--count: vehicles {args.first}..{args.first + count - 1} are not "
            f"within the scenario's 0..{scenario.n_vehicles - 1}"
        )
    if not 0 < base <= 65535 - stride * (count - 1):
        raise OptionError(f"--base-port: no room for {count} vehicles from {base}")
    return [
        (vid, template.format(port=base + stride * k))
        for k, vid in enumerate(range(args.first + 1, args.first + count + 1))
    ]


def add_keys_arguments(
    p: argparse.ArgumentParser,
    keys_help: str = "keys folder of `swarm keys init`: each vehicle's signing key, and the bus "
    "over TLS (tls/ endpoints) with the vehicle's certificate",
) -> None:
    """--signing-key FILE (one key for every link) or --keys DIR (each vehicle's own)."""
    signing = p.add_mutually_exclusive_group()
    signing.add_argument(
        "--signing-key", type=Path, help="MAVLink 2 signing key file (32 bytes, hex or text)"
    )
    signing.add_argument("--keys", type=Path, metavar="DIR", help=keys_help)


def signing_keys(
    args: argparse.Namespace, scenario: Scenario | None, vehicle_ids: Sequence[int]
) -> dict[int, bytes | None]:
    """Each vehicle's MAVLink signing key (None: unsigned) from add_keys_arguments' options
    (OptionError naming the option and the file, never a key). --keys needs the scenario:
    the mission its keys were made for."""
    try:
        if args.keys is not None:
            if scenario is None:
                raise ValueError("keys: needs --scenario, the mission the keys were made for")
            return dict(fleet_keys(args.keys, scenario.name, vehicle_ids))
        key = None if args.signing_key is None else read_key_file(args.signing_key, "signing-key")
    except ValueError as exc:
        raise OptionError.of(exc) from None
    return dict.fromkeys(vehicle_ids, key)


def keyed_bus(args: argparse.Namespace, identity: str) -> BusConfig:
    """The bus settings of the --zenoh-* options; with --keys, TLS with the certificate of
    `identity` and the fleet's access control (ValueError "option: reason")."""
    config = bus_config_of(args)
    if args.keys is None:
        return config
    if config.security is not None:
        raise ValueError("keys: gives the bus identity; leave out --zenoh-keys/--zenoh-identity")
    try:
        return replace(config, security=bus_security(args.keys, identity))
    except ValueError as exc:
        raise ValueError(f"keys: {exc}") from None
