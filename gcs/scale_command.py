"""`swarm scale BASE --count N`: a mission for a large swarm, scaled from a scenario
(`vehicle_link.mission.generate`), written as FOLDER/NAME.toml and judged by the preflight
(`swarm check`): one line for the file and what changed, then the findings and the summary.
Exit status as `swarm check`'s: 0 ok to fly, 1 errors, 2 bad input."""

from __future__ import annotations

import argparse
from pathlib import Path

from vehicle_link.errors import OptionError
from vehicle_link.mission.generate import scaled_scenario
from vehicle_link.mission.preflight import check, errors, summary_line


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("base", help="built-in scenario name (see `swarm scenarios`) or path")
    p.add_argument("--count", type=int, required=True, help="number of vehicles")
    p.add_argument(
        "--spacing",
        type=float,
        help="m between neighbours on the sphere (default: the base's Thomson spacing)",
    )
    p.add_argument(
        "--start-spacing",
        type=float,
        help="m between neighbours on the start grid (default: twice the separation)",
    )
    p.add_argument(
        "--rate",
        type=float,
        metavar="HZ",
        help="setpoint rate (default the base's; below it the sphere gain follows, keeping "
        "the sampled loop's K·T)",
    )
    p.add_argument("--name", help="scenario name and file stem (default BASE-COUNT)")
    p.add_argument(
        "--out", type=Path, default=Path("."), help="folder to write into (default: here)"
    )


def run(args: argparse.Namespace) -> int:
    if not args.out.is_dir():
        raise OptionError(f"--out: {args.out} is not a folder")
    try:
        path, scenario = scaled_scenario(
            args.base,
            args.count,
            args.out,
            args.name,
            args.spacing,
            args.start_spacing,
            args.rate,
        )
    except ValueError as exc:
        raise OptionError.of(exc) from None
    print(f"wrote {path}: {scenario.description}")
    findings = check(scenario)
    for finding in findings:
        print(finding.line())
    print(summary_line(str(path), findings))
    return 1 if errors(findings) else 0
