"""The SITL tier's flights, each flown once per session and shared by the tests that read
it (a formation flight costs one to three minutes).

ArduCopter flies them at `--speedup 2` (its own clock, and every process of the run on the
same one): what they measure is the same as at real time, measured on this machine kind,
paper-1 x1 / x2: sphere error 0.080 / 0.079 m, Thomson ratio 1.003 / 1.003, centroid
0.168 / 0.166 m, orbit error 0.080 / 0.077 m, min separation 1.017 / 1.009 m (78 s of wall
time instead of about 150 s); paper-2: 0.250 / 0.256 m, 1.057 / 1.057, 0.42 / 0.42 m.
PX4 SIH keeps its own pace (x1): the tier's real-time truth, with the guide's ArduCopter
flights (tests/e2e/test_guide.py)."""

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
#: autopilot -> the clock rate its flights are flown at (`swarm up --speedup`).
SPEEDUP = {"ardupilot": 2.0, "px4": 1.0}


@pytest.fixture(scope="session")
def sitl_flight(tmp_path_factory: pytest.TempPathFactory) -> SitlFlight:
    """`swarm up SCENARIO --vehicles AUTOPILOT-sitl --speedup SPEEDUP[AUTOPILOT]` for
    DURATION[SCENARIO] s (simulated), flown on first use; a flight that failed fails every
    test that asks for it again."""
    flown: dict[tuple[str, str], tuple[Path, dict[str, Any]] | Exception] = {}

    def flight(autopilot: str, scenario: str) -> tuple[Path, dict[str, Any]]:
        key = (autopilot, scenario)
        if key not in flown:
            out = tmp_path_factory.mktemp(f"{autopilot}-{scenario}")
            try:
                speedup = ("--speedup", str(SPEEDUP[autopilot]))
                flown[key] = fly_up(
                    scenario, f"{autopilot}-sitl", out, DURATION[scenario], None, *speedup
                )
            except Exception as exc:  # an assertion or a timeout: told to the next asker
                flown[key] = exc
                raise
        result = flown[key]
        if isinstance(result, Exception):
            pytest.fail(f"the {autopilot} {scenario} flight failed before: {result}")
        return result

    return flight
