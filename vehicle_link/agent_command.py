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
import sys
from dataclasses import replace
from pathlib import Path

from vehicle_link.agent import LAUNCH_MODES, Agent, AgentConfig, MissionFeed
from vehicle_link.autopilot import Autopilot
from vehicle_link.bus.options import add_bus_arguments
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.clock import add_clock_arguments, clock_of, use_clock
from vehicle_link.control import ControlParams
from vehicle_link.errors import OptionError
from vehicle_link.failsafe import LOST_ACTIONS, FailsafeParams
from vehicle_link.fleet_options import (
    add_keys_arguments,
    add_layout_arguments,
    keyed_bus,
    layout_urls,
    signing_keys,
)
from vehicle_link.fleet_secrets import vehicle_identity
from vehicle_link.mavlink_io import LinkConfig
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import Scenario
from vehicle_link.stop_signals import stop_event

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", type=int, help="vehicle id on the bus, 1..65535 (default 1)")
    p.add_argument("--mavlink", help="connection string: udpin:H:P, udpout:H:P, tcp:H:P, DEV,BAUD")
    p.add_argument("--all", action="store_true", help="every vehicle of --mission, one process")
    p.add_argument(
        "--mission",
        "--scenario",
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


def _configs(args: argparse.Namespace, scenario: Scenario) -> list[AgentConfig]:
    if not 0.0 < args.neighbour_max_age < float("inf"):
        raise OptionError(f"--neighbour-max-age: must be > 0 s, got {args.neighbour_max_age}")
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
            raise OptionError("--mavlink: required without --all")
        urls = [(1 if args.id is None else args.id, args.mavlink)]
    keys = signing_keys(args, scenario, [vid for vid, _ in urls])
    if args.tlog_dir:
        try:
            args.tlog_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OptionError(f"--tlog-dir: cannot create {args.tlog_dir}: {exc}") from None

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
    """Each agent's configuration and bus settings (ValueError, OptionError on bad input)."""
    return [
        (config, keyed_bus(args, vehicle_identity(config.vehicle_id)))
        for config in _configs(args, scenario)
    ]


async def _main(agents: list[tuple[AgentConfig, BusConfig]]) -> list[Exception]:
    """`fly_agents` until SIGINT or SIGTERM."""
    return await fly_agents(agents, stop_event())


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
        feed = MissionFeed(next(iter(sessions.values())), agents[0][0].mission, sole=True)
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
    scenario = load_scenario(args.mission)
    try:
        use_clock(clock_of(args))
        agents = agents_of(args, scenario)
    except (ValueError, OSError) as exc:
        raise OptionError.of(exc) from None
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    failures: list[BaseException] = []
    try:
        failures.extend(asyncio.run(_main(agents)))
    except* (OSError, TimeoutError, RuntimeError) as group:  # the bus sessions
        failures.extend(group.exceptions)
    for failure in failures:
        print(f"swarm agent: error: {failure}", file=sys.stderr)
    return 1 if failures else 0
