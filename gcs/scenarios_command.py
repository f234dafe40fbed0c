"""`swarm scenarios`: the built-in scenarios as a table."""

from __future__ import annotations

import argparse

from rich.console import Console
from rich.table import Table

from vehicle_link.mission.loader import builtin_names, load_scenario


def add_arguments(p: argparse.ArgumentParser) -> None:
    """No options."""


def run(args: argparse.Namespace) -> int:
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
