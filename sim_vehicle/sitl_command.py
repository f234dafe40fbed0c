"""`swarm sitl`: a mission's vehicles as real SITL autopilots (ArduCopter or PX4 SIH) on the
agents' port layout, until Ctrl-C / SIGTERM."""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Awaitable
from pathlib import Path

from sim_vehicle.sitl import (
    AUTOPILOTS,
    READY_TIMEOUT,
    SitlFleet,
    SitlInstance,
    SitlOptions,
    find_binaries,
    plan,
)
from vehicle_link.errors import FileError, OptionError
from vehicle_link.mission.loader import load_scenario
from vehicle_link.processes import ChildFailedError
from vehicle_link.stop_signals import stop_event


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", required=True, help="mission (built-in name or path)")
    p.add_argument(
        "--autopilot",
        choices=AUTOPILOTS,
        required=True,
        help="ardupilot: the arducopter build in $ARDUPILOT_SITL; px4: the PX4 SITL folder "
        "in $PX4_SITL_DIR",
    )
    p.add_argument("--count", type=int, help="number of vehicles (default: the rest)")
    p.add_argument("--first", type=int, default=0, help="first vehicle, 0-based scenario index")
    p.add_argument(
        "--workdir",
        type=Path,
        default=Path("runs/sitl"),
        help="parent of each instance's folder vehicle-ID/ (default runs/sitl)",
    )
    p.add_argument("--speedup", type=float, default=1.0, help="simulated clock rate (default 1)")
    p.add_argument(
        "--clock-epoch", type=float, metavar="UTC_S",
        help="the agents keep time on this run's sped-up clock (`swarm up --speedup` passes "
        "its epoch): the autopilots' timeouts on their streams stay unscaled",
    )  # fmt: skip
    p.add_argument(
        "--instance-offset",
        type=int,
        default=0,
        help="SITL instance number of the first vehicle (default 0): its ports are the "
        "layout's plus the offset; start the agents with the matching --base-port",
    )


HEADER = f"{'vehicle':>7}  {'autopilot':<9}  {'sysid':>5}  {'agent':<22}  {'camera':<22}  home"


def _line(i: SitlInstance) -> str:
    lat, lon, alt = i.home
    return (
        f"{i.vehicle_id:>7}  {i.autopilot:<9}  {i.sysid:>5}  {i.agent_url:<22}  "
        f"{i.camera_url:<22}  {lat:.7f},{lon:.7f},{alt:.2f}"
    )


async def _first(*waits: Awaitable[object]) -> None:
    """Until the first of `waits` is done; the others cancelled."""
    futures = [asyncio.ensure_future(w) for w in waits]
    await asyncio.wait(futures, return_when=asyncio.FIRST_COMPLETED)
    for future in futures:
        future.cancel()


async def _main(fleet: SitlFleet) -> int:

    stop = stop_event()
    async with fleet:
        ready = asyncio.ensure_future(fleet.wait_ready(READY_TIMEOUT))
        await _first(ready, stop.wait())
        if stop.is_set():  # stopped while starting
            print("stopped", flush=True)
            return 0
        try:
            ready.result()
        except (ChildFailedError, TimeoutError) as exc:
            print(f"swarm sitl: error: {exc}", file=sys.stderr)
            return 1
        print(HEADER)
        for instance in fleet.instances:
            print(_line(instance))
        print(f"running; logs in {fleet.instances[0].cwd.parent}; Ctrl-C stops", flush=True)
        await _first(stop.wait(), fleet.failed.wait())
    if fleet.failure is not None:
        print(f"swarm sitl: error: {fleet.failure}", file=sys.stderr)
        return 1
    print("stopped", flush=True)
    return 0


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.mission)
    try:
        options = SitlOptions(
            autopilot=args.autopilot,
            count=args.count,
            first=args.first,
            speedup=args.speedup,
            workdir=args.workdir,
            offset=args.instance_offset,
            shared_clock=args.clock_epoch is not None,
        )
    except ValueError as exc:
        raise OptionError.of(exc) from None
    try:
        binaries = find_binaries(args.autopilot)
    except ValueError as exc:  # names the environment variable
        raise FileError(str(exc)) from None
    try:
        instances = plan(scenario, options, binaries)
    except ValueError as exc:
        raise OptionError.of(exc) from None
    return asyncio.run(_main(SitlFleet(instances)))
