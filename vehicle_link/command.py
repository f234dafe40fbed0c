"""`swarm agent`: one agent (`--id I --mavlink CONN`) or every agent of a scenario (`--all`)
in one process, each with its own MAVLink link and bus identity, sharing one Zenoh session.
With `--keys DIR` (a `swarm keys init` folder) each link signs with its vehicle's key and
each agent has a session of its own, with its vehicle's certificate, so that the bus's
access control holds every agent to its own vehicle's keys.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from vehicle_link.agent import LAUNCH_MODES, Agent, AgentConfig, MissionFeed
from vehicle_link.autopilot import Autopilot
from vehicle_link.bus.options import add_bus_arguments, bus_config_of
from vehicle_link.bus.tls import bus_security
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.clock import add_clock_arguments, clock_of, use_clock
from vehicle_link.control import ControlParams
from vehicle_link.failsafe import LOST_ACTIONS, FailsafeParams
from vehicle_link.keys import fleet_keys, vehicle_identity
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mavlink_io import LinkConfig
from vehicle_link.mission.loader import ScenarioError, load_scenario
from vehicle_link.mission.schema import Scenario
from vehicle_link.signing import read_key_file

log = logging.getLogger(__name__)


#: The SITL layouts `swarm emulate` reproduces: vehicle i's connection string.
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
    (ScenarioError naming the option and the file, never a key). --keys needs the scenario:
    the mission its keys were made for."""
    try:
        if args.keys is not None:
            if scenario is None:
                raise ValueError("keys: needs --scenario, the mission the keys were made for")
            return dict(fleet_keys(args.keys, scenario.name, vehicle_ids))
        key = None if args.signing_key is None else read_key_file(args.signing_key, "signing-key")
    except ValueError as exc:
        raise ScenarioError(f"--{exc}") from None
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


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", type=int, help="vehicle id on the bus, 1..65535 (default 1)")
    p.add_argument("--mavlink", help="connection string: udpin:H:P, udpout:H:P, tcp:H:P, DEV,BAUD")
    p.add_argument("--all", action="store_true", help="every vehicle of --mission, one process")
    p.add_argument(
        "--mission",
        "--scenario",
        dest="scenario",
        required=True,
        help="mission file or built-in scenario (origin, geofence, envelope, bus name): "
        "required, never assumed, since it bounds where the vehicles may fly",
    )
    p.add_argument("--autopilot", choices=("auto", *sorted(Autopilot.registry)), default="auto")
    add_layout_arguments(p, "with --all")
    add_bus_arguments(p)
    add_clock_arguments(p)
    p.add_argument(
        "--rate",
        type=float,
        help="control loop rate, Hz (default: the mission's formation.setpoint_rate)",
    )
    p.add_argument("--lost-action", choices=LOST_ACTIONS, default="land")
    p.add_argument(
        "--neighbour-max-age",
        type=float,
        default=ControlParams.max_age,
        metavar="SECONDS",
        help="ignore neighbour states older than this, s (default %(default)s)",
    )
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
    add_keys_arguments(p)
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
    if not 0.0 < args.neighbour_max_age < float("inf"):
        raise ScenarioError(f"--neighbour-max-age: must be > 0 s, got {args.neighbour_max_age}")
    control = ControlParams(
        envelope=scenario.envelope,
        avoidance=scenario.avoidance,
        max_age=args.neighbour_max_age,
        lead=scenario.vehicle.tracking_lag,
        anchor=scenario.vehicle.anchor,
    )
    failsafe = FailsafeParams(lost_action=args.lost_action)
    if args.all:
        urls = layout_urls(args, scenario)
    else:
        if not args.mavlink:
            raise ScenarioError("--mavlink: required without --all")
        urls = [(1 if args.id is None else args.id, args.mavlink)]
    keys = signing_keys(args, scenario, [vid for vid, _ in urls])
    if args.tlog_dir:
        try:
            args.tlog_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ScenarioError(f"--tlog-dir: cannot create {args.tlog_dir}: {exc}") from None

    def link(url: str, vid: int) -> LinkConfig:
        tlog = args.tlog_dir / f"vehicle-{vid}.tlog" if args.tlog_dir else None
        return LinkConfig(url, signing_key=keys[vid], tlog=tlog)

    return [
        AgentConfig(
            vehicle_id=vid,
            mission=scenario.name,
            link=link(url, vid),
            origin=scenario.origin,
            control=replace(control, station=None if args.no_staging else station(scenario, vid)),
            failsafe=failsafe,
            autopilot=args.autopilot,
            rate=args.rate or scenario.formation.setpoint_rate,
            launch=args.launch,
        )
        for vid, url in urls
    ]


def agents_of(args: argparse.Namespace, scenario: Scenario) -> list[tuple[AgentConfig, BusConfig]]:
    """Each agent's configuration and bus settings (ValueError, ScenarioError on bad input)."""
    return [
        (config, keyed_bus(args, vehicle_identity(config.vehicle_id)))
        for config in _configs(args, scenario)
    ]


async def _main(agents: list[tuple[AgentConfig, BusConfig]]) -> list[Exception]:
    """`fly_agents` until SIGINT or SIGTERM."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    return await fly_agents(agents, stop)


async def fly_agents(
    agents: list[tuple[AgentConfig, BusConfig]], stop: asyncio.Event
) -> list[Exception]:
    """Fly each (agent, its bus settings) until stop. Agents with equal bus settings share
    one session: all of them without --keys; with it each agent has its own identity, hence
    its own session. Every agent reads the bus through one MissionFeed (one mission: each
    message decoded once), on the first session. The agents that failed, as errors naming
    their vehicle (the others fly on)."""
    async with contextlib.AsyncExitStack() as stack:
        sessions: dict[BusConfig, Bus] = {}
        for _, bus_config in agents:
            if bus_config not in sessions:
                sessions[bus_config] = await stack.enter_async_context(Bus(bus_config))
        feed = MissionFeed(next(iter(sessions.values())), agents[0][0].mission)
        failures: list[Exception] = []
        async with asyncio.TaskGroup() as tasks:
            for config, bus_config in agents:
                agent = Agent(config, sessions[bus_config], feed=feed)
                tasks.create_task(_fly(agent, stop, failures))
    return failures


async def _fly(agent: Agent, stop: asyncio.Event, failures: list[Exception]) -> None:
    """One agent of the process until stop; its failure (a vehicle that never answered, a
    link that cannot open) is reported and kept, and the process's other agents fly on."""
    vid = agent.config.vehicle_id
    try:
        await agent.run(stop)
    except* (OSError, TimeoutError, RuntimeError) as group:
        for exc in _leaves(group):
            failures.append(RuntimeError(f"vehicle {vid}: {exc}"))
            log.error("vehicle %d: agent failed: %s; the other agents fly on", vid, exc)


def _leaves(group: BaseExceptionGroup[Exception]) -> list[Exception]:
    """The exceptions of a (nested) exception group."""
    return [
        leaf
        for exc in group.exceptions
        for leaf in (_leaves(exc) if isinstance(exc, BaseExceptionGroup) else [exc])
    ]


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    try:
        use_clock(clock_of(args))
        agents = agents_of(args, scenario)
    except (ValueError, OSError) as exc:
        raise ScenarioError(f"--{exc}") from None
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    failures: list[BaseException] = []
    try:
        failures.extend(asyncio.run(_main(agents)))
    except* (OSError, TimeoutError, RuntimeError) as group:  # the bus sessions
        failures.extend(group.exceptions)
    for failure in failures:
        print(f"swarm agent: error: {failure}", file=sys.stderr)
    return 1 if failures else 0
