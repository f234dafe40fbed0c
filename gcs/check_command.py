"""`swarm check MISSION [--json]`: preflight validation of a mission without flying.

First the schema (the loader: a bad file is one line "FILE: KEY: reason", exit 2), then the
mission as a whole (`vehicle_link.mission.preflight`): one line per finding,
`LEVEL KEY: message (numbers)`, errors first, then a summary line. Exit status: 0 no errors
(warnings are printed), 1 at least one error (the mission must not fly), 2 bad input.

`--json` prints one JSON object instead (also for a file the loader rejects, before the
error line on stderr):

    {"mission": SPEC, "source": FILE, "scenario": NAME | null, "ok": bool,
     "errors": E, "warnings": W,
     "findings": [{"level": "error"|"warning", "key": KEY, "message": ..., "check": NAME,
                   "values": {name: number}}]}

where a schema problem is one finding with check "schema" (key "" when the problem is the
file as a whole: unreadable, not TOML).
"""

from __future__ import annotations

import argparse
import json
import re

from vehicle_link.errors import FileError
from vehicle_link.mission.loader import parse_scenario, scenario_source
from vehicle_link.mission.preflight import Finding, check, errors, summary_line, warnings

EXIT_OK = 0
EXIT_ERRORS = 1

_KEY = re.compile(r"^([A-Za-z_][\w.\[\]]*): (.*)$", re.DOTALL)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", help="built-in scenario name (see `swarm scenarios`) or path")
    p.add_argument("--json", action="store_true", help="print the findings as one JSON object")


def schema_finding(message: str, source: str | None) -> Finding:
    """The loader's one line "FILE: KEY: reason" as a finding (key "" for the file)."""
    rest = message
    if source is not None and rest.startswith(f"{source}: "):
        rest = rest[len(source) + 2 :]
        match = _KEY.match(rest)
        if match:
            return Finding("error", match.group(1), match.group(2), "schema")
    return Finding("error", "", rest, "schema")


def report(
    spec: str, source: str | None, name: str | None, findings: list[Finding]
) -> dict[str, object]:
    """The --json object."""
    return {
        "mission": spec,
        "source": source,
        "scenario": name,
        "ok": not errors(findings),
        "errors": len(errors(findings)),
        "warnings": len(warnings(findings)),
        "findings": [f.as_dict() for f in findings],
    }


def run(args: argparse.Namespace) -> int:
    spec = str(args.mission)
    source: str | None = None
    try:
        text, source = scenario_source(spec)
        scenario = parse_scenario(text, source)
    except FileError as exc:
        if args.json:
            print(
                json.dumps(report(spec, source, None, [schema_finding(str(exc), source)]), indent=2)
            )
        raise  # `swarm` prints the line on stderr and exits 2
    findings = check(scenario)
    if args.json:
        print(json.dumps(report(spec, source, scenario.name, findings), indent=2))
    else:
        for finding in findings:
            print(finding.line())
        print(summary_line(source, findings))
    return EXIT_ERRORS if errors(findings) else EXIT_OK
