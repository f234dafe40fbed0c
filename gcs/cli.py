"""The `swarm` command line.

Exit status: 0 success, 1 a run that failed, 2 bad input (scenario file, option value).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeRemainingColumn
from rich.table import Table

from gcs import command as gcs_command
from sim_vehicle import command as emulate_command
from vehicle_link import command as agent_command
from vehicle_link.mission.loader import ScenarioError, builtin_names, load_scenario

EXIT_BAD_INPUT = 2
#: Runs are shown with a progress bar once they have taken this long (s).
PROGRESS_AFTER = 1.0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    table = Table(title="Built-in scenarios (any path to a .toml file works as well)")
    for column in ("name", "N", "mode", "obstacles", "description"):
        table.add_column(column)
    for name in builtin_names():
        s = load_scenario(name)
        table.add_row(
            name, str(s.n_vehicles), s.formation.mode, str(len(s.obstacles)), s.description
        )
    Console().print(table)
    return 0


class _LazyProgress:
    """A progress bar that appears only for runs taking longer than PROGRESS_AFTER."""

    def __init__(self, total: float, label: str) -> None:
        self._start = time.monotonic()
        self._total = total
        self._label = label
        self._bar: Progress | None = None
        self._task = TaskID(0)

    def __call__(self, sim_time: float) -> None:
        if self._bar is None:
            if time.monotonic() - self._start < PROGRESS_AFTER:
                return
            self._bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.completed:.1f}/{task.total:.0f} s simulated"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
                transient=True,
            )
            self._bar.start()
            self._task = self._bar.add_task(self._label, total=self._total)
        self._bar.update(self._task, completed=sim_time)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def _cmd_sim(args: argparse.Namespace) -> int:
    from gcs.figures import render_run_figure
    from gcs.metrics import compute_metrics
    from gcs.simulate import SimOptions, simulate

    scenario = load_scenario(args.scenario)
    try:
        options = SimOptions(duration=args.duration, dt=args.dt, seed=args.seed)
    except ValueError as exc:
        raise ScenarioError(f"--{exc}") from None
    out = Path(args.out) if args.out else Path("runs") / scenario.name
    out.mkdir(parents=True, exist_ok=True)

    progress = _LazyProgress(options.duration or scenario.duration, f"sim {scenario.name}")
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
    render_run_figure(traj, metrics, out / "figure.png")
    print(json.dumps(metrics, indent=2))
    print(
        f"wrote {out / 'metrics.json'}, {out / 'trajectories.npz'}, {out / 'figure.png'}",
        file=sys.stderr,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm", description="Formation tracking of a ground target with MAVLink drones."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p_list = sub.add_parser("scenarios", help="list the built-in scenarios")
    p_list.set_defaults(func=_cmd_scenarios)

    p_sim = sub.add_parser("sim", help="run a scenario headless, faster than real time")
    p_sim.add_argument("scenario", help="built-in scenario name (see `swarm scenarios`) or path")
    p_sim.add_argument("--duration", type=float, help="simulated seconds (default: scenario's)")
    p_sim.add_argument("--dt", type=float, default=0.02, help="physics step, s (default 0.02)")
    p_sim.add_argument("--out", help="output folder (default runs/SCENARIO)")
    p_sim.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p_sim.set_defaults(func=_cmd_sim)

    p_agent = sub.add_parser("agent", help="run one vehicle's agent, or every agent (--all)")
    agent_command.add_arguments(p_agent)
    p_agent.set_defaults(func=agent_command.run)

    p_gcs = sub.add_parser("gcs", help="run the ground station (formation command) on the bus")
    gcs_command.add_arguments(p_gcs)
    p_gcs.set_defaults(func=gcs_command.run)

    p_emu = sub.add_parser("emulate", help="emulate N MAVLink vehicles (ArduPilot or PX4 SITL)")
    emulate_command.add_arguments(p_emu)
    p_emu.set_defaults(func=emulate_command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ScenarioError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("swarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
