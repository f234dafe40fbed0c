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
from rich.table import Table

from gcs import action_command, check_command, keys_command
from gcs import command as gcs_command
from gcs import plot as plot_command
from gcs import replay as replay_command
from gcs.progress import LazyProgress
from sim_vehicle import camera_command, sitl_command
from sim_vehicle import command as emulate_command
from sim_vehicle.sitl import VEHICLES
from vehicle_link import command as agent_command
from vehicle_link import doctor_command, response_command
from vehicle_link.bus import router as router_command
from vehicle_link.mission.loader import ScenarioError, builtin_names, load_scenario

EXIT_BAD_INPUT = 2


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
    render_run_figure(traj, metrics, out / "figure.png")
    print(json.dumps(metrics, indent=2))
    print(
        f"wrote {out / 'metrics.json'}, {out / 'trajectories.npz'}, {out / 'figure.png'}",
        file=sys.stderr,
    )
    return 0


def _cmd_up(args: argparse.Namespace) -> int:
    from gcs.up import UpOptions, up
    from vehicle_link.processes import ChildFailedError

    try:
        options = UpOptions(
            scenario=args.scenario,
            out=Path(args.out),
            seed=args.seed,
            duration=args.duration,
            flavour=args.flavour,
            join_timeout=args.join_timeout,
            keys=args.keys,
            vehicles=args.vehicles,
        )
    except ValueError as exc:
        raise ScenarioError(f"--{exc}") from None
    try:
        metrics, folder = up(options)
    except (ChildFailedError, TimeoutError, ValueError) as exc:
        print(f"swarm up: error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(metrics, indent=2))
    _print_metrics_table(metrics)
    print(f"flight folder: {folder}\nfigure: {folder / 'figure.png'}", file=sys.stderr)
    return 0


def _print_metrics_table(metrics: dict[str, object]) -> None:
    table = Table(title=f"{metrics.get('scenario')}: metrics")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, value in metrics.items():
        if isinstance(value, float):
            table.add_row(key, f"{value:.4g}")
        elif isinstance(value, int | str | bool) or value is None:
            table.add_row(key, str(value))
    Console(stderr=True).print(table)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm", description="Formation tracking of a ground target with MAVLink drones."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p_list = sub.add_parser("scenarios", help="list the built-in scenarios")
    p_list.set_defaults(func=_cmd_scenarios)

    p_check = sub.add_parser("check", help="preflight: validate a mission file without flying")
    check_command.add_arguments(p_check)
    p_check.set_defaults(func=check_command.run)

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

    p_action = sub.add_parser("action", help="ask the agents for an action (take-off, land, ...)")
    action_command.add_arguments(p_action)
    p_action.set_defaults(func=action_command.run)

    p_emu = sub.add_parser("emulate", help="emulate N MAVLink vehicles (ArduPilot or PX4 SITL)")
    emulate_command.add_arguments(p_emu)
    p_emu.set_defaults(func=emulate_command.run)

    p_camera = sub.add_parser("camera", help="simulated tracking cameras on real autopilots (SITL)")
    camera_command.add_arguments(p_camera)
    p_camera.set_defaults(func=camera_command.run)

    p_sitl = sub.add_parser("sitl", help="run a mission's vehicles as real SITL autopilots")
    sitl_command.add_arguments(p_sitl)
    p_sitl.set_defaults(func=sitl_command.run)

    p_up = sub.add_parser(
        "up", help="fly a scenario end to end: emulator, agents and ground station on loopback"
    )
    p_up.add_argument("scenario", help="built-in scenario name or path")
    p_up.add_argument("--out", default="runs", help="parent of the flight folder (default runs)")
    p_up.add_argument("--seed", type=int, default=0, help="emulator random seed (default 0)")
    p_up.add_argument("--duration", type=float, help="s flown in formation (default: scenario's)")
    p_up.add_argument(
        "--vehicles",
        choices=VEHICLES,
        default="emulator",
        help="what the agents fly: the emulator (default), or real SITL autopilots started "
        "by `swarm sitl` with `swarm camera` as their tracking cameras",
    )
    p_up.add_argument(
        "--flavour",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="the emulator's autopilot flavour (default ardupilot)",
    )
    p_up.add_argument(
        "--join-timeout",
        type=float,
        help="s allowed to take off and join (default 90; 240 on SITL, whose EKF needs GPS first)",
    )
    p_up.add_argument(
        "--keys",
        type=Path,
        metavar="DIR",
        help="fly secured with this `swarm keys init` folder of the scenario: the bus over TLS "
        "with access control, every vehicle link signed with its vehicle's key",
    )
    p_up.set_defaults(func=_cmd_up)

    p_replay = sub.add_parser("replay", help="recompute the estimate and metrics of a flight")
    p_replay.add_argument("folder", help="flight folder (written by `swarm up` or `swarm gcs`)")
    p_replay.set_defaults(func=replay_command.run)

    p_plot = sub.add_parser("plot", help="draw the run figure of a flight or sim folder")
    p_plot.add_argument("folder", help="flight folder or `swarm sim` output folder")
    p_plot.add_argument("--out", help="figure path (default FOLDER/figure.png)")
    p_plot.set_defaults(func=plot_command.run)

    p_doctor = sub.add_parser(
        "doctor", help="preflight: check every vehicle link of a mission and the bus"
    )
    doctor_command.add_arguments(p_doctor)
    p_doctor.set_defaults(func=doctor_command.run)

    p_response = sub.add_parser(
        "response", help="fly one vehicle's response manoeuvres and print what it measured"
    )
    response_command.add_arguments(p_response)
    p_response.set_defaults(func=response_command.run)

    p_router = sub.add_parser("router", help="route the swarm bus between hosts (Zenoh router)")
    router_command.add_arguments(p_router)
    p_router.set_defaults(func=router_command.run)

    p_keys = sub.add_parser("keys", help="make the fleet's signing keys and bus certificates")
    keys_command.add_arguments(p_keys)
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
