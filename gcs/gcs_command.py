"""`swarm gcs --mission S [--headless] [--web [HOST:]PORT [--web-control]]`: the ground
station on the bus, with the live terminal view (and its action keys) unless --headless,
where it logs instead; with --web, the live map page too, served by this process (gcs.web,
loaded only then), view only unless --web-control (commands with the console's key:
gcs.web.control).

The bus session opens first and the station (with its tracker: filterpy and scipy, about a
second to import) is imported once it listens, so that a restarted ground station is back
on the bus for its agents at once (`python -m bench.startup` measures it)."""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import sys
from pathlib import Path

from rich.console import Console
from rich.logging import RichHandler

from gcs.gathering import GATHER, check_window
from gcs.recording import TRUTH_LOG, BusRecorder, start_flight_folder
from gcs.web.address import WEB_KEY_ENV, WebAddress, console_key, parse_web_address
from vehicle_link.bus.options import add_bus_arguments, bus_config_of
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.clock import add_clock_arguments, clock_of, use_clock
from vehicle_link.errors import OptionError
from vehicle_link.laws.checks import require_positive
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import Scenario
from vehicle_link.stop_signals import stop_event

log = logging.getLogger(__name__)
#: The environment variable that gives --gather's default (so a parent, or a benchmark that
#: runs `swarm gcs`, can turn gathering off: 0).
GATHER_ENV = "SWARM_GCS_GATHER"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mission",
        "--scenario",
        dest="mission",
        required=True,
        help="mission file or built-in scenario: required, never assumed, since it bounds "
        "where the vehicles may fly",
    )
    p.add_argument(
        "--headless",
        action="store_true",
        help="no terminal view: log lines only (also the mode without a terminal)",
    )
    p.add_argument("--rate", type=float, default=10.0, help="command rate, Hz (default 10)")
    p.add_argument(
        "--gather",
        type=float,
        metavar="S",
        default=os.environ.get(GATHER_ENV, str(GATHER)),
        help="observations arriving together (a camera round) make one command: wait for "
        f"the round at most S s (default {GATHER:g}, or ${GATHER_ENV}); 0: one command per "
        "observation, at once",
    )
    p.add_argument(
        "--record",
        type=Path,
        metavar="FOLDER",
        help="write the flight folder here: the scenario and every bus message (bus.jsonl)",
    )
    p.add_argument(
        "--web",
        metavar="[HOST:]PORT",
        help="serve the live map page (view only unless --web-control) at "
        "http://HOST:PORT/; HOST defaults to 127.0.0.1, this machine only. Another host "
        "(0.0.0.0: every interface) shows the mission's positions to whoever can reach the "
        "port, without login: give it only on a network you trust",
    )
    p.add_argument(
        "--web-control",
        action="store_true",
        help="let the page command the vehicles (arm-takeoff, start, hold, land, rtl, each "
        "confirmed on the page): only a browser given the console's key, printed in its "
        "address (#key=...), can; the key is new at every start",
    )
    add_bus_arguments(p)
    add_clock_arguments(p)


async def _main(
    scenario: Scenario,
    rate: float,
    gather: float,
    bus_config: BusConfig,
    console: Console | None,
    recorder: BusRecorder | None = None,
    web: WebAddress | None = None,
    truth: Path | None = None,
    web_key: tuple[str, bool] | None = None,
) -> None:
    """Run the station (rate: Hz; gather: s), the view when given a console and the web console at
    `web` (the emulator's truth log read from `truth`, when it is written there; commanding
    with `web_key`, (key, whether to print it), else view only), until SIGINT or SIGTERM
    (or q in the view)."""
    stop = stop_event()
    async with Bus(bus_config) as bus:
        log.info("on the bus, listening on %s", ", ".join(bus_config.listen) or "no endpoint")
        if recorder is not None:
            recorder.attach(bus)
        from gcs.live_view import run_live_view  # the station and its tracker (module doc)
        from gcs.station import GroundStation, StationConfig

        station = GroundStation(StationConfig(scenario=scenario, rate=rate, gather=gather), bus)
        page, tail = None, None
        if web is not None:
            from gcs.web.control import ActionDesk  # aiohttp: with --web only
            from gcs.web.server import StationSource, WebConsole
            from gcs.web.truth import TruthTail

            tail = None if truth is None else TruthTail(truth)
            desk = None if web_key is None else ActionDesk(station, web_key[0])
            page = WebConsole(StationSource(station, tail, desk), web, desk=desk)
            url = await page.start()
            if web_key is None:
                said = f"{url} (view only)"
            elif web_key[1]:
                said = f"{url}#key={web_key[0]} (control: this address can command the swarm)"
            else:
                said = f"{url} (control: with the key of its address as it was handed out)"
            print(f"swarm gcs: web console on {said}", file=sys.stderr, flush=True)
        try:
            async with asyncio.TaskGroup() as tasks:
                tasks.create_task(station.run(stop))
                if page is not None:
                    tasks.create_task(page.run(stop))
                if console is not None:
                    tasks.create_task(run_live_view(station, stop, console))
        finally:
            if tail is not None:
                tail.close()


def _web_key(args: argparse.Namespace) -> tuple[str, bool] | None:
    """The console's key with --web-control, and whether it was made here (else handed down:
    not printed again); None without. ValueError for --web-control alone or a bad key."""
    if not args.web_control:
        return None
    if args.web is None:
        raise ValueError("--web-control: give --web [HOST:]PORT too")
    return console_key(), WEB_KEY_ENV not in os.environ


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.mission)
    try:
        require_positive(args, "rate")  # as StationConfig does, before the bus opens
        check_window(args.gather, args.rate)
        use_clock(clock_of(args))
        bus_config = bus_config_of(args)
        web = None if args.web is None else parse_web_address(args.web)
        web_key = _web_key(args)
    except ValueError as exc:
        raise OptionError.of(exc) from None
    console = None if args.headless or not sys.stdout.isatty() else Console()
    if console is None:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
        if not args.headless:
            log.warning("stdout is not a terminal: running headless")
    else:  # warnings only, drawn by the view's console
        logging.basicConfig(level=logging.WARNING, handlers=[RichHandler(console=console)])
    recorder, truth = None, None
    if args.record is not None:
        start_flight_folder(args.record, args.mission)
        recorder = BusRecorder(args.record, scenario.name)
        truth = args.record / TRUTH_LOG  # where `swarm up` has the emulator write it
    try:
        asyncio.run(
            _main(
                scenario, args.rate, args.gather, bus_config, console, recorder, web, truth, web_key
            )
        )
    finally:
        if recorder is not None:
            recorder.close()
    return 0
