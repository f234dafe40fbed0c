"""`swarm camera`: simulated tracking cameras on real autopilots; a clean stop on Ctrl-C /
SIGTERM, SIGUSR1 starts waiting targets."""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from pathlib import Path

from sim_vehicle.camera_link import CameraLinkConfig, Cameras, sitl_camera_urls
from sim_vehicle.sitl import AUTOPILOTS
from vehicle_link.clock import add_clock_arguments, clock_of, use_clock
from vehicle_link.errors import OptionError
from vehicle_link.mission.loader import load_scenario
from vehicle_link.stop_signals import stop_event


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mission", "--scenario", required=True, help="scenario (name or path): targets, origin"
    )
    p.add_argument("--autopilot", choices=AUTOPILOTS, required=True)
    p.add_argument("--count", type=int, help="number of vehicles (default: the scenario's)")
    p.add_argument(
        "--first", type=int, default=0, help="cameras of the vehicles from index I on (default 0)"
    )
    p.add_argument(
        "--truth-log",
        type=Path,
        help="stream the ground truth (targets, the vehicles' reported positions) to this "
        "JSON Lines file",
    )
    p.add_argument(
        "--targets-wait-signal",
        action="store_true",
        help="targets wait at their start until the process gets SIGUSR1",
    )
    p.add_argument(
        "--instance-offset",
        type=int,
        default=0,
        help="SITL instance number of the first vehicle, as given to `swarm sitl` (default 0)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the cameras (default 0)")
    add_clock_arguments(p)


def config_from_args(args: argparse.Namespace) -> CameraLinkConfig:
    scenario = load_scenario(args.mission)
    count = args.count or max(scenario.n_vehicles - args.first, 1)
    try:
        urls = sitl_camera_urls(args.autopilot, count, args.instance_offset)
        return CameraLinkConfig(
            scenario=scenario,
            autopilot=args.autopilot,
            urls=urls,
            first=args.first,
            seed=args.seed,
            truth_log=args.truth_log,
            targets_wait=args.targets_wait_signal,
        )
    except ValueError as exc:
        raise OptionError.of(exc) from None


async def _main(config: CameraLinkConfig) -> None:
    cameras = Cameras(config)
    stop = stop_event()
    asyncio.get_running_loop().add_signal_handler(signal.SIGUSR1, cameras.start_targets)
    for k, sysid in enumerate(cameras.sysids):
        print(f"camera {sysid}: {config.urls[k]} ({config.autopilot})")
    print("cameras running; Ctrl-C stops", flush=True)
    try:
        await cameras.run(stop)
    finally:
        for (sysid, reason), n in sorted(cameras.dropped().items()):
            print(f"camera {sysid}: input dropped: {n} {reason}", flush=True)
        print(f"stopped ({cameras.sent} tracking reports sent)", flush=True)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    try:
        use_clock(clock_of(args))  # the run's clock: the targets move on it
    except ValueError as exc:
        raise OptionError.of(exc) from None
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    failures: list[BaseException] = []
    try:
        asyncio.run(_main(config))
    except* OSError as group:  # a link refused for too long, a truth log that cannot be written
        failures.extend(group.exceptions)
    for failure in failures:
        print(f"swarm camera: error: {failure}", file=sys.stderr)
    return 1 if failures else 0
