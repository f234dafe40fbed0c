"""Vehicle response profiles: named `[vehicle]` tables, each fitted to an autopilot the
emulator stands in for, so that a mission flown on the emulator predicts the flight on it.

A mission selects one with `[vehicle] profile = "NAME"`; the keys it sets itself win over
the profile's. Fitted on this project's SITL runs (docs/autopilots.md) as a dead time
(`response_delay`, s) then a first-order lag (`time_constant`, s) under the acceleration
limit (5 m/s²), to a 3 m/s velocity step in the air, 10 % and 90 % of it reached at:

| profile | measured (SITL) | the profile's point mass |
| --- | --- | --- |
| arducopter-sitl | 0.56 s / 1.38 s | 0.56 s / 1.38 s |
| px4-sih | 0.22 s / 0.89 s | 0.26 s / 0.88 s |

`tracking_lag` (s) is how far each trails a centre orbiting at 1.5 m/s (ArduCopter 0.06 m,
PX4 SIH 0.27 m: 0.2 s).

How well each predicts its SITL's formation (tests/sitl/test_emulator_predicts.py):
px4-sih within the stated bounds (what remains is PX4 SIH's EKF wander); arducopter-sitl
not yet: a dead time delays every command, where ArduCopter shapes a step but follows a
smooth command almost at once, so the emulated formation is far worse than ArduCopter's.
Its response delay fits the gains flown on ArduCopter itself (measured there).
"""

from __future__ import annotations

from collections.abc import Mapping

#: The profiles by name: the `[vehicle]` keys each sets. "point-mass" is the schema's
#: defaults: a vehicle that answers a setpoint at once.
PROFILES: dict[str, dict[str, float]] = {
    "point-mass": {},
    "arducopter-sitl": {"response_delay": 0.5, "time_constant": 0.35, "tracking_lag": 0.0},
    "px4-sih": {"response_delay": 0.2, "time_constant": 0.22, "tracking_lag": 0.2},
}


def with_profile(table: Mapping[str, object]) -> dict[str, object]:
    """A `[vehicle]` table with its profile's keys filled in where it sets none (a table
    without `profile`, or with an unknown one, comes back as it is: the schema reports
    the unknown name)."""
    name = table.get("profile")
    if not isinstance(name, str) or name not in PROFILES:
        return dict(table)
    return {**PROFILES[name], **table}
