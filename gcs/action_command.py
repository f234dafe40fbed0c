"""`swarm action ACTION [--id I ...] --mission S [--yes]`: one operator action for every
vehicle of a mission (or the listed ids), confirmed on the terminal unless --yes.

It waits for an agent to subscribe to the mission's action key, publishes the request,
then prints the agents' status events until every addressed agent has told its outcome
(`outcome`: for arm-takeoff, armed and climbed, or refused; for the others, done or refused)
or --timeout seconds have passed, and then each vehicle's outcome. "Every vehicle" means the
scenario's ids 1..N and any other agent seen present on the bus (its presence may be learnt
after the request is sent). Exit status: 0 every addressed agent did it, 1 some refused or
told no outcome in time (or nobody listens, or not confirmed), 2 bad input, or no terminal
to confirm on and no --yes.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys

from gcs.operator_actions import (
    ActionPublisher,
    Outcome,
    addressed_ids,
    addressed_text,
    answers,
    outcome,
    question,
)
from vehicle_link.bus import keys
from vehicle_link.bus.options import add_bus_arguments, bus_config_of
from vehicle_link.bus.schema import ACTIONS, MAX_ID, ActionRequest, StatusEvent
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.errors import OptionError
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import Scenario

ORIGIN = "swarm action"
#: s --timeout defaults to for arm-takeoff: an agent retries arming a cold autopilot (its
#: --arm-timeout), then climbs, before it tells the outcome.
ARM_TAKEOFF_TIMEOUT = 180.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=ACTIONS, help="the action")
    p.add_argument(
        "--id",
        dest="ids",
        type=int,
        action="append",
        default=[],
        metavar="I",
        help="a vehicle id (repeat for several; default: every vehicle of the mission)",
    )
    p.add_argument(
        "--mission", "--scenario", dest="mission", required=True, help="scenario or mission file"
    )
    p.add_argument("--yes", action="store_true", help="do not ask for confirmation (scripts)")
    p.add_argument(
        "--wait",
        type=float,
        default=5.0,
        help="seconds to wait for a listening agent (default 5)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        help="seconds to wait for the outcomes once the request is sent (default: --wait, "
        f"or {ARM_TAKEOFF_TIMEOUT:g} for arm-takeoff)",
    )
    add_bus_arguments(p)


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.mission)
    bad = [i for i in args.ids if not 1 <= i <= MAX_ID]
    if bad:
        raise OptionError(f"--id: vehicle ids are 1..{MAX_ID}, got {bad[0]}")
    for name in ("wait", "timeout"):
        value = getattr(args, name)
        if value is not None and not value > 0:
            raise OptionError(f"--{name}: must be > 0 s, got {value}")
    timeout = args.timeout
    if timeout is None:
        timeout = ARM_TAKEOFF_TIMEOUT if args.action == "arm-takeoff" else args.wait
    try:
        bus_config = bus_config_of(args)
    except ValueError as exc:
        raise OptionError.of(exc) from None
    ask = question(args.action, args.ids, scenario.n_vehicles, scenario.name)
    if not args.yes:
        if not sys.stdin.isatty():
            raise OptionError(
                f"{args.action} changes how aircraft move: confirm it on a terminal, or pass --yes"
            )
        if input(f"{ask} ").strip().lower() not in ("y", "yes"):
            print("not confirmed: nothing sent", file=sys.stderr)
            return 1
    ids = tuple(args.ids)
    return asyncio.run(_request(args.action, ids, scenario, bus_config, args.wait, timeout))


async def _request(
    action: str,
    ids: tuple[int, ...],
    scenario: Scenario,
    bus_config: BusConfig,
    wait: float,
    timeout: float,
) -> int:
    """Publish the request, print the answers and the outcomes; the exit status."""
    mission = scenario.name
    present: set[int] = set()
    heard: set[int] = set()
    told: dict[int, Outcome] = {}
    sent: list[ActionRequest] = []
    done = asyncio.Event()

    def addressed() -> set[int]:
        return addressed_ids(ids, present, scenario.n_vehicles)

    def on_presence(key: str, alive: bool) -> None:
        vid = keys.vehicle_id_of(key)
        if vid is not None and alive:
            present.add(vid)

    def on_status(_key: str, event: StatusEvent) -> None:
        if not sent or not sent[0].applies_to(event.id):
            return  # before the request, or not for us
        detail = f" ({event.detail})" if event.detail else ""
        print(f"vehicle {event.id}: {event.status}{detail}", flush=True)
        if answers(sent[0], event):
            heard.add(event.id)
        said = outcome(sent[0], event)
        if said is not None:
            told[event.id] = said
            if addressed() <= told.keys():
                done.set()

    async with Bus(bus_config) as bus:
        bus.watch_presence(keys.vehicle_presence(mission, "*"), on_presence)
        bus.subscribe(keys.vehicle(mission, "*", "status"), StatusEvent, on_status)
        if not await bus.wait_matching(keys.action(mission), wait):
            print(
                f"swarm: no agent of mission {mission} listens for actions (waited {wait:g} s)",
                file=sys.stderr,
            )
            return 1
        sent.append(ActionPublisher(bus, mission, ORIGIN).send(action, ids))
        whom = addressed_text(ids, 0) if ids else f"every vehicle of mission {mission}"
        print(f"sent {action} to {whom}", flush=True)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(done.wait(), timeout)
    return _report(action, addressed(), heard, told, timeout)


def _report(
    action: str, addressed: set[int], heard: set[int], told: dict[int, Outcome], timeout: float
) -> int:
    """Print each addressed vehicle's outcome (failures and silences on stderr: `heard` are
    the vehicles that answered at all); the exit status."""
    for vid in sorted(addressed):
        said = told.get(vid)
        if said is None:
            if vid in heard:
                print(
                    f"swarm: vehicle {vid}: {action} no outcome in {timeout:g} s", file=sys.stderr
                )
            continue
        line = f"vehicle {vid}: {action} {'done' if said.done else 'failed'}"
        line += f": {said.detail}" if said.detail else ""
        print(line if said.done else f"swarm: {line}", file=sys.stdout if said.done else sys.stderr)
    silent = sorted(addressed - told.keys() - heard)
    if silent:
        names = ", ".join(str(v) for v in silent)
        print(
            f"swarm: no answer to {action} from vehicle {names} in {timeout:g} s", file=sys.stderr
        )
    return 0 if all(vid in told and told[vid].done for vid in addressed) else 1
