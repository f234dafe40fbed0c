"""The import graph of the four packages, by layer: what docs/architecture.md draws.

    python docs/import_graph.py            the Mermaid graph of the layers, as the doc has it
    python docs/import_graph.py --modules  every module-to-module import, one per line
    python docs/import_graph.py --check    exit 1, naming each import, where a layer imports
                                           one above it

Every `import` and `from ... import` counts, those inside functions too (the commands import
their heavy modules lazily, and a lazy import is still a dependency).
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("gcs", "estimator", "sim_vehicle", "vehicle_link")

#: The layers, top first: a module may import its own layer and the ones below it only.
#: vehicle_link is two layers: the agent (the MAVLink link and what flies one vehicle) and the
#: shared base every package stands on (laws, mission, bus, frames, records, fleet secrets).
LAYERS: tuple[tuple[str, str], ...] = (
    ("gcs", "ground station and orchestration (gcs/)"),
    ("emulator", "vehicle emulator and SITL launcher (sim_vehicle/)"),
    ("agent", "agent: MAVLink link, autopilots, failsafe, doctor (vehicle_link/)"),
    ("estimator", "target estimator (estimator/)"),
    ("base", "shared base: laws, mission, bus, frames, records (vehicle_link/)"),
)

#: vehicle_link modules that make up the agent layer (every other one is the shared base).
AGENT_MODULES = frozenset(
    {
        "action_decisions",
        "agent",
        "autopilot",
        "agent_command",
        "control",
        "doctor",
        "doctor_command",
        "failsafe",
        "mavlink_io",
        "response",
        "response_command",
        "stepping",
        "stream_watch",
    }
)


def layer_of(module: str) -> str:
    """The layer of a dotted module name of the project."""
    top, _, rest = module.partition(".")
    if top == "gcs":
        return "gcs"
    if top == "sim_vehicle":
        return "emulator"
    if top == "estimator":
        return "estimator"
    return "agent" if rest.split(".")[0] in AGENT_MODULES else "base"


def _modules() -> Iterator[tuple[str, Path]]:
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            yield name, path


def _imported(module: str, path: Path, known: set[str]) -> set[str]:
    """The project modules `module` imports (a `from P import name` counts as P.name when
    that is a module, P otherwise)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.update(
                f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names
            )
    return {m for m in found if m in known and m != module}


def edges() -> list[tuple[str, str]]:
    """Every (importer, imported) pair of project modules, sorted."""
    modules = dict(_modules())
    known = set(modules)
    return sorted((m, d) for m, path in modules.items() for d in _imported(m, path, known))


def upward(pairs: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """The imports that go from a layer to one above it."""
    rank = {name: i for i, (name, _) in enumerate(LAYERS)}
    return [(m, d) for m, d in pairs if rank[layer_of(d)] < rank[layer_of(m)]]


def mermaid(pairs: list[tuple[str, str]]) -> str:
    """The layer graph as a Mermaid flowchart: an arrow wherever a module of one layer
    imports one of another (`--modules` lists the imports behind each)."""
    order = [name for name, _ in LAYERS]
    arrows = sorted(
        {(layer_of(m), layer_of(d)) for m, d in pairs if layer_of(m) != layer_of(d)},
        key=lambda ab: (order.index(ab[0]), order.index(ab[1])),
    )
    lines = ["flowchart TD"]
    lines += [f'    {name}["{text}"]' for name, text in LAYERS]
    lines += [f"    {a} --> {b}" for a, b in arrows]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--modules", action="store_true", help="every module import")
    group.add_argument("--check", action="store_true", help="fail on an upward import")
    args = parser.parse_args(argv)
    pairs = edges()
    if args.modules:
        print("\n".join(f"{m} -> {d}" for m, d in pairs))
    elif args.check:
        bad = upward(pairs)
        for m, d in bad:
            print(f"{m} ({layer_of(m)}) imports {d} ({layer_of(d)}), a layer above it")
        return 1 if bad else 0
    else:
        print(mermaid(pairs), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
