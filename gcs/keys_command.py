"""`swarm keys init DIR --mission M`: make the fleet's secrets (see `vehicle_link.fleet_secrets`).

Prints where each file went, never a key. Besides the keys it writes `router.json5`, the
router's Zenoh configuration (TLS and access control, file paths only) for
`swarm router --zenoh-config DIR/router.json5 --listen tls/0.0.0.0:7447`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vehicle_link.bus.tls import bus_security, zenoh_document
from vehicle_link.errors import FileError
from vehicle_link.fleet_secrets import MANIFEST, ROUTER, init_keys
from vehicle_link.mission.loader import load_scenario

ROUTER_CONFIG = "router.json5"


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="keys_command", required=True)
    init = sub.add_parser("init", help="create a keys folder (refuses an existing one)")
    init.add_argument("folder", type=Path, metavar="DIR", help="folder to create")
    init.add_argument("--mission", required=True, help="built-in scenario name or path")
    signing = init.add_mutually_exclusive_group()
    signing.add_argument(
        "--per-vehicle",
        dest="signing",
        action="store_const",
        const="per-vehicle",
        help="one MAVLink signing key per vehicle link (the default)",
    )
    signing.add_argument(
        "--fleet-key",
        dest="signing",
        action="store_const",
        const="fleet",
        help="one MAVLink signing key shared by every vehicle link",
    )
    init.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME",
        help="host name or IP address the certificates are also valid for, e.g. the "
        "router's (repeatable; 127.0.0.1 and localhost always are)",
    )
    init.set_defaults(func=run_init, signing="per-vehicle")


def run_init(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.mission)
    vehicles = list(range(1, scenario.n_vehicles + 1))
    try:
        manifest = init_keys(args.folder, scenario.name, vehicles, args.signing, args.host)
    except ValueError as exc:
        raise FileError(str(exc)) from None
    router = manifest.folder / ROUTER_CONFIG
    document = zenoh_document(bus_security(manifest.folder.resolve(), ROUTER))
    router.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    print(f"keys of mission {manifest.mission!r} in {manifest.folder} ({MANIFEST} lists them):")
    print(f"  fleet CA certificate  {manifest.ca_certificate}")
    for name, (certificate, private_key) in manifest.certificates.items():
        print(f"  {name:<20}  {certificate}, {private_key}")
    for vid, path in manifest.signing_keys.items():
        print(f"  MAVLink signing key of vehicle {vid}  {path}")
    print(f"  router's Zenoh configuration  {router}")
    return 0
