"""The --zenoh-* command-line options shared by every command that joins the swarm bus.

With --zenoh-config, the file's settings hold except where an option is given (see
`BusConfig`). Without --zenoh-mode, the mode is the file's; without a file, a session that
only connects (no --zenoh-listen) is a Zenoh client and one that listens is a peer: clients
are routed by the peer or router they connect to, while two peers connected to a third do
not hear each other (peers route only for clients).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from vehicle_link.bus.tls import bus_security
from vehicle_link.bus.zenoh_io import BusConfig


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--zenoh-connect",
        action="append",
        default=[],
        metavar="EP",
        help="bus endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    p.add_argument(
        "--zenoh-listen",
        action="append",
        default=[],
        metavar="EP",
        help="bus endpoint to listen on (repeatable)",
    )
    p.add_argument(
        "--zenoh-mode",
        choices=("peer", "client"),
        help="default: the --zenoh-config file's, else client when only connecting, else peer",
    )
    p.add_argument("--zenoh-config", type=Path, help="Zenoh JSON5 configuration file")  # fmt: skip
    p.add_argument(
        "--zenoh-keys",
        type=Path,
        metavar="DIR",
        help="keys folder of `swarm keys init`: mutual TLS (tls/ endpoints) and access control",
    )
    p.add_argument(
        "--zenoh-identity", metavar="NAME", help="with --zenoh-keys: gcs, router or vehicle-ID"
    )


def bus_config_of(args: argparse.Namespace) -> BusConfig:
    """The bus settings of the --zenoh-* options (ValueError on a bad one, ZenohConfigError
    on a bad --zenoh-config file)."""
    mode = args.zenoh_mode
    if mode is None and args.zenoh_config is None:
        mode = "client" if args.zenoh_connect and not args.zenoh_listen else "peer"
    security = None
    if args.zenoh_keys is not None or args.zenoh_identity is not None:
        if args.zenoh_keys is None or args.zenoh_identity is None:
            raise ValueError("zenoh-keys: --zenoh-keys and --zenoh-identity go together")
        try:
            security = bus_security(args.zenoh_keys, args.zenoh_identity)
        except ValueError as exc:
            raise ValueError(f"zenoh-keys: {exc}") from None
    return BusConfig(
        mode=mode,
        connect=tuple(args.zenoh_connect),
        listen=tuple(args.zenoh_listen),
        config_file=args.zenoh_config,
        security=security,
    )
