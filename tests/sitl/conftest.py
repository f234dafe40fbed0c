"""The SITL tier's flights, each flown once per session and shared by the tests that read
it (a formation flight costs two to three minutes)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from tests.sitl.support import fly_up

#: s flown in formation: paper-1's last 60 s window after the formation has gathered;
#: paper-2 and paper-4 their missions' 60 s.
DURATION = {"paper-1": 90.0, "paper-2": 60.0, "paper-4": 60.0}
#: (autopilot, scenario) -> the flight folder and its metrics.
SitlFlight = Callable[[str, str], tuple[Path, dict[str, Any]]]


@pytest.fixture(scope="session")
def sitl_flight(tmp_path_factory: pytest.TempPathFactory) -> SitlFlight:
    """`swarm up SCENARIO --vehicles AUTOPILOT-sitl` for DURATION[SCENARIO] s, flown on first
    use; a flight that failed fails every test that asks for it again."""
    flown: dict[tuple[str, str], tuple[Path, dict[str, Any]] | Exception] = {}

    def flight(autopilot: str, scenario: str) -> tuple[Path, dict[str, Any]]:
        key = (autopilot, scenario)
        if key not in flown:
            out = tmp_path_factory.mktemp(f"{autopilot}-{scenario}")
            try:
                flown[key] = fly_up(scenario, f"{autopilot}-sitl", out, DURATION[scenario])
            except Exception as exc:  # an assertion or a timeout: told to the next asker
                flown[key] = exc
                raise
        result = flown[key]
        if isinstance(result, Exception):
            pytest.fail(f"the {autopilot} {scenario} flight failed before: {result}")
        return result

    return flight
