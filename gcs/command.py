"""`swarm gcs --mission S --headless`: the ground station core on the bus (the live view,
group actions and recording come with issue #5)."""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
from pathlib import Path

from gcs.station import GroundStation, StationConfig
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.mission.loader import ScenarioError, load_scenario


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mission",
        "--scenario",
        dest="mission",
        default="paper-1",
        help="scenario or mission file (default paper-1)",
    )
    p.add_argument("--headless", action="store_true", help="no terminal view (the only mode yet)")
    p.add_argument("--rate", type=float, default=10.0, help="command rate, Hz (default 10)")
    p.add_argument("--zenoh-connect", action="append", default=[], metavar="EP")
    p.add_argument("--zenoh-listen", action="append", default=[], metavar="EP")
    p.add_argument("--zenoh-mode", choices=("peer", "client"), default="peer")
    p.add_argument("--zenoh-config", type=Path, help="Zenoh JSON5 configuration file")


async def _main(config: StationConfig, bus_config: BusConfig) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    async with Bus(bus_config) as bus:
        await GroundStation(config, bus).run(stop)


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.mission)
    try:
        config = StationConfig(scenario=scenario, rate=args.rate)
        bus_config = BusConfig(
            mode=args.zenoh_mode,
            connect=tuple(args.zenoh_connect),
            listen=tuple(args.zenoh_listen),
            config_file=args.zenoh_config,
        )
    except ValueError as exc:
        raise ScenarioError(f"--{exc}") from None
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    asyncio.run(_main(config, bus_config))
    return 0
