"""`swarm plot FOLDER`: the run figure of `swarm sim` for a flight folder or a sim folder.

A flight folder (bus.jsonl) is rebuilt from its log (gcs.flight); a `swarm sim` folder is
drawn from its trajectories.npz and metrics.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from gcs.flight import flight_metrics, read_flight
from gcs.recording import BUS_LOG
from gcs.trajectories import Trajectory
from vehicle_link.errors import FileError
from vehicle_link.flight_log import FlightLogError


def load_run(folder: Path) -> tuple[Trajectory, dict[str, Any]]:
    """The trajectory and metrics of a flight or sim folder."""
    if (folder / BUS_LOG).exists():
        metrics, trajectory = flight_metrics(read_flight(folder))
        return trajectory, metrics
    npz, metrics_file = folder / "trajectories.npz", folder / "metrics.json"
    if not npz.exists():
        raise FlightLogError(f"{folder}: neither a flight folder ({BUS_LOG}) nor a sim folder")
    try:
        metrics = json.loads(metrics_file.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise FlightLogError(f"{metrics_file}: cannot read: {exc}") from None
    return Trajectory.load(npz), metrics


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("folder", help="flight folder or `swarm sim` output folder")
    p.add_argument("--out", help="figure path (default FOLDER/figure.png)")


def run(args: argparse.Namespace) -> int:
    folder = Path(args.folder)
    out = Path(args.out) if args.out else folder / "figure.png"
    try:
        trajectory, metrics = load_run(folder)
    except (FlightLogError, ValueError) as exc:
        raise FileError(str(exc)) from None
    from gcs.figures import render_run_figure  # matplotlib: 0.5 s, for the figure only

    render_run_figure(trajectory, metrics, out)
    print(out)
    return 0
