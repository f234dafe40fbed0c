"""`swarm up SCENARIO`: the whole system flown end to end (gcs.up), its metrics printed as
JSON and as a table; a run that fell behind its clock (gcs.keeping_up) says why and exits
DEGRADED unless --allow-degraded."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from vehicle_link.errors import OptionError
from vehicle_link.layouts import VEHICLES

#: Exit status of a run that fell behind its clock (without --allow-degraded).
DEGRADED = 3


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in scenario name or path")
    p.add_argument("--out", default="runs", help="parent of the flight folder (default runs)")
    p.add_argument("--seed", type=int, default=0, help="emulator random seed (default 0)")
    p.add_argument("--duration", type=float, help="s flown in formation (default: scenario's)")
    p.add_argument(
        "--vehicles",
        choices=VEHICLES,
        default="emulator",
        help="what the agents fly: the emulator (default), or real SITL autopilots started "
        "by `swarm sitl` with `swarm camera` as their tracking cameras",
    )
    p.add_argument(
        "--flavour",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="the emulator's autopilot flavour (default ardupilot)",
    )
    p.add_argument(
        "--join-timeout",
        type=float,
        help="s allowed to take off and join (default 90; 240 on SITL, whose EKF needs GPS first)",
    )
    p.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        help="run the whole system K times faster than real time (emulated vehicles; default "
        "1): every process's clock, rate and timeout",
    )
    p.add_argument(
        "--allow-degraded",
        action="store_true",
        help="exit 0 even when the run fell behind its clock (metrics.json `degraded`)",
    )
    p.add_argument(
        "--keys",
        type=Path,
        metavar="DIR",
        help="fly secured with this `swarm keys init` folder of the scenario: the bus over TLS "
        "with access control, every vehicle link signed with its vehicle's key",
    )

    p.add_argument(
        "--count",
        type=int,
        metavar="N",
        help="fly the scenario scaled to N vehicles (as `swarm scale SCENARIO --count N` "
        "writes it; the flight folder keeps that mission)",
    )
    p.add_argument(
        "--rate",
        type=float,
        metavar="HZ",
        help="with --count: the scaled mission's setpoint rate (as `swarm scale --rate`)",
    )
    p.add_argument(
        "--agent-processes",
        type=int,
        metavar="K",
        help="run the agents in K `swarm agent --all` processes, the vehicles shared evenly "
        "(default: one on the emulator, one per vehicle on SITL)",
    )
    p.add_argument(
        "--web",
        metavar="[HOST:]PORT",
        help="the ground station serves the live map page there (view only unless "
        "--web-control; HOST defaults "
        "to 127.0.0.1, this machine only: see `swarm gcs --help`)",
    )
    p.add_argument(
        "--web-control",
        action="store_true",
        help="the page may command the vehicles, each action confirmed on it; its address, "
        "said once it answers, carries a key made for the run (#key=...) without which "
        "nothing is accepted",
    )


def run(args: argparse.Namespace) -> int:
    from gcs.up import UpOptions, up  # the whole system: imported to fly, not to parse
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
            speedup=args.speedup,
            web=args.web,
            count=args.count,
            rate=args.rate,
            web_control=args.web_control,
            agent_processes=args.agent_processes,
        )
    except ValueError as exc:
        raise OptionError.of(exc) from None
    try:
        metrics, folder = up(options)
    except (ChildFailedError, TimeoutError, ValueError) as exc:
        print(f"swarm up: error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(metrics, indent=2))
    _print_metrics_table(metrics)
    print(f"flight folder: {folder}\nfigure: {folder / 'figure.png'}", file=sys.stderr)
    for reason in metrics["degraded"]:
        print(f"swarm up: degraded run: {reason}", file=sys.stderr)
    return DEGRADED if metrics["degraded"] and not args.allow_degraded else 0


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
