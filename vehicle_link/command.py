"""`swarm agent`: one agent (`--id I --mavlink CONN`) or every agent of a scenario (`--all`)
in one process, each with its own MAVLink link and bus identity, sharing one Zenoh session.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from pathlib import Path

from vehicle_link.agent import Agent, AgentConfig
from vehicle_link.autopilot import Autopilot
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.control import ControlParams
from vehicle_link.failsafe import LOST_ACTIONS, FailsafeParams
from vehicle_link.mavlink_io import LinkConfig, read_key
from vehicle_link.mission.loader import ScenarioError, load_scenario
from vehicle_link.mission.schema import Scenario

#: The SITL layouts `swarm emulate` reproduces: vehicle i's connection string.
LAYOUTS = {
    "ardupilot": ("tcp:127.0.0.1:{port}", 5760, 10),
    "px4": ("udpin:127.0.0.1:{port}", 14540, 1),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", type=int, help="vehicle id on the bus, 1..65535 (default 1)")
    p.add_argument("--mavlink", help="connection string: udpin:H:P, udpout:H:P, tcp:H:P, DEV,BAUD")
    p.add_argument("--all", action="store_true", help="every vehicle of --scenario, one process")
    p.add_argument(
        "--scenario",
        "--mission",
        dest="scenario",
        default="paper-1",
        help="scenario or mission file (origin, envelope, bus name); default paper-1",
    )
    p.add_argument("--autopilot", choices=("auto", *sorted(Autopilot.registry)), default="auto")
    p.add_argument(
        "--layout",
        choices=tuple(LAYOUTS),
        default="ardupilot",
        help="with --all: the emulator/SITL port layout to connect to",
    )
    p.add_argument("--base-port", type=int, help="with --all: first port of the layout")
    p.add_argument("--zenoh-connect", action="append", default=[], metavar="EP")
    p.add_argument("--zenoh-listen", action="append", default=[], metavar="EP")
    p.add_argument("--zenoh-mode", choices=("peer", "client"), default="peer")
    p.add_argument("--zenoh-config", type=Path, help="Zenoh JSON5 configuration file")
    p.add_argument(
        "--rate",
        type=float,
        help="control loop rate, Hz (default: the mission's formation.setpoint_rate)",
    )
    p.add_argument("--lost-action", choices=LOST_ACTIONS, default="land")
    p.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file (32 bytes)")


def _configs(args: argparse.Namespace, scenario: Scenario) -> list[AgentConfig]:
    control = ControlParams(envelope=scenario.envelope, avoidance=scenario.avoidance)
    failsafe = FailsafeParams(lost_action=args.lost_action)
    key = None
    if args.signing_key:
        try:
            key = read_key(args.signing_key.read_bytes())
        except OSError as exc:
            raise ScenarioError(
                f"--signing-key: cannot read {args.signing_key}: {exc.strerror or exc}"
            ) from None
    if args.all:
        template, default_port, stride = LAYOUTS[args.layout]
        base = args.base_port or default_port
        links = [
            (i + 1, LinkConfig(template.format(port=base + stride * i), signing_key=key))
            for i in range(scenario.n_vehicles)
        ]
    else:
        if not args.mavlink:
            raise ScenarioError("--mavlink: required without --all")
        link = LinkConfig(args.mavlink, signing_key=key)
        links = [(1 if args.id is None else args.id, link)]
    return [
        AgentConfig(
            vehicle_id=vid,
            mission=scenario.name,
            link=link,
            origin=scenario.origin,
            control=control,
            failsafe=failsafe,
            autopilot=args.autopilot,
            rate=args.rate or scenario.formation.setpoint_rate,
        )
        for vid, link in links
    ]


async def _main(configs: list[AgentConfig], bus_config: BusConfig) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    async with Bus(bus_config) as bus, asyncio.TaskGroup() as tasks:
        for config in configs:
            tasks.create_task(Agent(config, bus).run(stop))


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    try:
        configs = _configs(args, scenario)
        bus_config = BusConfig(
            mode=args.zenoh_mode,
            connect=tuple(args.zenoh_connect),
            listen=tuple(args.zenoh_listen),
            config_file=args.zenoh_config,
        )
    except (ValueError, OSError) as exc:
        raise ScenarioError(f"--{exc}") from None
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    failures: list[BaseException] = []
    try:
        asyncio.run(_main(configs, bus_config))
    except* (OSError, TimeoutError, RuntimeError) as group:
        failures.extend(group.exceptions)
    for failure in failures:
        print(f"swarm agent: error: {failure}", file=sys.stderr)
    return 1 if failures else 0
