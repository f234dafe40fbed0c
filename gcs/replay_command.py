"""`swarm replay FOLDER`: the estimate and metrics of a flight recomputed from its bus log
(gcs/replay.py), printed as JSON. The tracker is imported only to replay, not to parse."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vehicle_link.errors import FileError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("folder", help="flight folder (written by `swarm up` or `swarm gcs`)")


def run(args: argparse.Namespace) -> int:
    from gcs.replay import replay
    from vehicle_link.flight_log import FlightLogError

    try:
        metrics = replay(Path(args.folder))
    except (FlightLogError, ValueError) as exc:
        raise FileError(str(exc)) from None
    print(json.dumps(metrics, indent=2))
    return 0
