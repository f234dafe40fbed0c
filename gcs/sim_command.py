"""`swarm sim SCENARIO`: the scenario flown headless, faster than real time; writes
metrics.json, trajectories.npz and figure.png."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from gcs.metrics import compute_metrics
from gcs.progress import LazyProgress
from gcs.simulate import SimOptions, simulate
from vehicle_link.errors import OptionError
from vehicle_link.mission.loader import load_scenario


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in scenario name (see `swarm scenarios`) or path")
    p.add_argument("--duration", type=float, help="simulated seconds (default: scenario's)")
    p.add_argument("--dt", type=float, default=0.02, help="physics step, s (default 0.02)")
    p.add_argument("--out", help="output folder (default runs/SCENARIO)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    try:
        options = SimOptions(duration=args.duration, dt=args.dt, seed=args.seed)
    except ValueError as exc:
        raise OptionError.of(exc) from None
    out = Path(args.out) if args.out else Path("runs") / scenario.name
    out.mkdir(parents=True, exist_ok=True)

    progress = LazyProgress(options.duration or scenario.duration, f"sim {scenario.name}")
    started = time.perf_counter()
    try:
        traj = simulate(scenario, options, progress)
    finally:
        progress.close()
    wall = time.perf_counter() - started

    metrics = compute_metrics(traj, scenario.metrics)
    metrics.update(
        seed=options.seed,
        dt=options.dt,
        wall_seconds=wall,
        realtime_factor=float(traj.t[-1]) / wall if wall > 0 else None,
    )
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    traj.save(out / "trajectories.npz")
    from gcs.figures import render_run_figure  # matplotlib: 0.5 s, for the figure only

    render_run_figure(traj, metrics, out / "figure.png")
    print(json.dumps(metrics, indent=2))
    print(
        f"wrote {out / 'metrics.json'}, {out / 'trajectories.npz'}, {out / 'figure.png'}",
        file=sys.stderr,
    )
    return 0
