"""`swarm replay FOLDER`: the estimate and metrics of a flight recomputed from its bus log
(gcs/replay.py), printed as JSON; with --web, the flight played back in the web console's
page instead (gcs/web/replay.py). The tracker is imported only to replay, not to parse."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gcs.web.address import parse_web_address
from vehicle_link.errors import FileError, OptionError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("folder", help="flight folder (written by `swarm up` or `swarm gcs`)")
    p.add_argument(
        "--web",
        metavar="[HOST:]PORT",
        help="instead, play the flight back in the web console's page at http://HOST:PORT/ "
        "(a time slider, play, speed) until Ctrl-C; HOST defaults to 127.0.0.1, this "
        "machine only (see `swarm gcs --help`)",
    )


def run(args: argparse.Namespace) -> int:
    if args.web is not None:
        return _serve(Path(args.folder), args.web)
    from gcs.replay import replay
    from vehicle_link.flight_log import FlightLogError

    try:
        metrics = replay(Path(args.folder))
    except (FlightLogError, ValueError) as exc:
        raise FileError(str(exc)) from None
    print(json.dumps(metrics, indent=2))
    return 0


def _serve(folder: Path, web: str) -> int:
    try:
        address = parse_web_address(web)
    except ValueError as exc:
        raise OptionError.of(exc) from None
    from gcs.web.replay import serve_replay
    from gcs.web.server import UPDATE_HZ  # aiohttp: loaded to serve only
    from vehicle_link.flight_log import FlightLogError

    try:
        serve_replay(folder, address, UPDATE_HZ)
    except (FlightLogError, ValueError) as exc:
        raise FileError(str(exc)) from None
    return 0
