"""`swarm agent`: one agent (`--id I --mavlink CONN`) or every agent of a scenario (`--all`)
in one process, each with its own MAVLink link and bus identity, sharing one Zenoh session.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from dataclasses import replace
from pathlib import Path

from vehicle_link.agent import LAUNCH_MODES, Agent, AgentConfig, MissionFeed
from vehicle_link.autopilot import Autopilot
from vehicle_link.bus.options import add_bus_arguments, bus_config_of
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.control import ControlParams
from vehicle_link.failsafe import LOST_ACTIONS, FailsafeParams
from vehicle_link.mavlink_io import LinkConfig, read_key_file
from vehicle_link.mission.loader import ScenarioError, load_scenario
from vehicle_link.mission.schema import Scenario

#: The SITL layouts `swarm emulate` reproduces: vehicle i's connection string.
LAYOUTS = {
    "ardupilot": ("tcp:127.0.0.1:{port}", 5760, 10),
    "px4": ("udpin:127.0.0.1:{port}", 14540, 1),
}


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
    add_layout_arguments(p, "with --all")
    add_bus_arguments(p)
    p.add_argument(
        "--rate",
        type=float,
        help="control loop rate, Hz (default: the mission's formation.setpoint_rate)",
    )
    p.add_argument("--lost-action", choices=LOST_ACTIONS, default="land")
    p.add_argument(
        "--launch",
        choices=LAUNCH_MODES,
        default="auto",
        help="take off on the first formation command (auto) or on an arm-takeoff action",
    )
    p.add_argument(
        "--no-staging",
        action="store_true",
        help="join the formation from where the vehicle is, not from its mission start position",
    )
    p.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file (32 bytes)")
    p.add_argument("--tlog-dir", type=Path, help="write DIR/vehicle-<id>.tlog for each agent")


def station(scenario: Scenario, vid: int) -> tuple[float, float, float] | None:
    """Vehicle vid's start position in the mission (None for a vehicle it does not list)."""
    if not 1 <= vid <= scenario.n_vehicles:
        return None
    x, y, z = scenario.vehicles[vid - 1].position
    return (float(x), float(y), float(z))


def layout_urls(args: argparse.Namespace, scenario: Scenario) -> list[tuple[int, str]]:
    """(bus id, connection string) of the vehicles chosen by add_layout_arguments' options."""
    template, default_port, stride = LAYOUTS[args.layout]
    base = args.base_port or default_port
    count = scenario.n_vehicles - args.first if args.count is None else args.count
    if not (args.first >= 0 and count >= 1 and args.first + count <= scenario.n_vehicles):
        raise ScenarioError(
            f"--first/--count: vehicles {args.first}..{args.first + count - 1} are not "
            f"within the scenario's 0..{scenario.n_vehicles - 1}"
        )
    if not 0 < base <= 65535 - stride * (count - 1):
        raise ScenarioError(f"--base-port: no room for {count} vehicles from {base}")
    return [
        (vid, template.format(port=base + stride * k))
        for k, vid in enumerate(range(args.first + 1, args.first + count + 1))
    ]


def _configs(args: argparse.Namespace, scenario: Scenario) -> list[AgentConfig]:
    control = ControlParams(envelope=scenario.envelope, avoidance=scenario.avoidance)
    failsafe = FailsafeParams(lost_action=args.lost_action)
    key = None
    if args.signing_key:
        try:
            key = read_key_file(args.signing_key, "--signing-key")
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
    if args.tlog_dir:
        try:
            args.tlog_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ScenarioError(f"--tlog-dir: cannot create {args.tlog_dir}: {exc}") from None

    def link(url: str, vid: int) -> LinkConfig:
        tlog = args.tlog_dir / f"vehicle-{vid}.tlog" if args.tlog_dir else None
        return LinkConfig(url, signing_key=key, tlog=tlog)

    if args.all:
        links = [(vid, link(url, vid)) for vid, url in layout_urls(args, scenario)]
    else:
        if not args.mavlink:
            raise ScenarioError("--mavlink: required without --all")
        vid = 1 if args.id is None else args.id
        links = [(vid, link(args.mavlink, vid))]
    return [
        AgentConfig(
            vehicle_id=vid,
            mission=scenario.name,
            link=config,
            origin=scenario.origin,
            control=replace(control, station=None if args.no_staging else station(scenario, vid)),
            failsafe=failsafe,
            autopilot=args.autopilot,
            rate=args.rate or scenario.formation.setpoint_rate,
            launch=args.launch,
        )
        for vid, config in links
    ]


async def _main(configs: list[AgentConfig], bus_config: BusConfig) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    async with Bus(bus_config) as bus, asyncio.TaskGroup() as tasks:
        feed = MissionFeed(bus, configs[0].mission)  # one mission: each message decoded once
        for config in configs:
            tasks.create_task(Agent(config, bus, feed=feed).run(stop))


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    try:
        configs = _configs(args, scenario)
        bus_config = bus_config_of(args)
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
