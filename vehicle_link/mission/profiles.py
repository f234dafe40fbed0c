"""Vehicle response profiles: named `[vehicle]` tables, each fitted to an autopilot the
emulator stands in for, so that a mission flown on the emulator predicts the flight on it.

A mission selects one with `[vehicle] profile = "NAME"`; the keys it sets itself win over
the profile's. Fitted on this project's SITL runs (docs/autopilots.md):

- px4-sih: a dead time (`response_delay`, s) then a first-order lag (`time_constant`, s)
  under the acceleration limit (5 m/s²). PX4 SIH follows the setpoints by its own estimate,
  but that estimate is 0.12-0.38 m/s off the truth (correlated over seconds, read from
  the flight logs): the vehicle is pushed as by a gust the formation cannot
  see, which is how the profile models it (`wind_sigma` 0.3 m/s, `wind_tau` 4 s). Its
  setpoints carry the position they lead to (`anchor` 1 m), so that PX4's position loop
  takes the push out (Thomson ratio 1.028 -> 1.004 on PX4 SIH, paper-1).
- arducopter-sitl: ArduCopter shapes its velocity target (jerk about 5 m/s³, acceleration
  3.2 m/s², both read off the SITL step) and follows a smooth command almost at once; a
  step reaches 3 % of itself only after 0.2 s. The profile shapes the same way
  (`max_jerk`, `max_accel_h`) after a dead time (`dead_time`) of 0.12 s: the step's
  0.2 s makes the emulated formation trail its centre twice as far as ArduCopter's (0.37
  against 0.16 m), 0.12 s matches the formation (0.23 m) and keeps the step within 0.1 s.
  `response_delay` 0.5 s is what the gains flown on ArduCopter itself were fitted to.

A 3 m/s velocity step in the air, 10 % and 90 % of it reached at:

| profile | measured (SITL) | the profile's emulated vehicle |
| --- | --- | --- |
| arducopter-sitl | 0.56 s / 1.38 s | 0.46 s / 1.36 s |
| px4-sih | 0.22 s / 0.89 s | 0.26 s / 0.88 s |

`takeoff_delay` (s): from the take-off command to the climb (the motors spooling up), and
`land_detect` (s): from touch-down to disarmed, read off `swarm response` on each SITL
(tests/sitl/test_response.py: ArduCopter 3.3 and 2.4 s, PX4 SIH 4.5 and 5.1 s).

`tracking_lag` (s) is how far each trails a centre orbiting at 1.5 m/s (ArduCopter 0.06 m,
PX4 SIH 0.27 m: 0.2 s).

How well each predicts its SITL's formation: tests/sitl/test_emulator_predicts.py.
"""

from __future__ import annotations

from collections.abc import Mapping

#: The profiles by name: the `[vehicle]` keys each sets. "point-mass" is the schema's
#: defaults: a vehicle that answers a setpoint at once.
PROFILES: dict[str, dict[str, float]] = {
    "point-mass": {},
    "arducopter-sitl": {
        "response_delay": 0.5,
        "dead_time": 0.12,
        "max_jerk": 5.0,
        "max_accel_h": 3.2,
        "time_constant": 0.17,
        "tracking_lag": 0.0,
        "takeoff_delay": 3.3,
        "land_detect": 2.4,
    },
    "px4-sih": {
        "response_delay": 0.2,
        "time_constant": 0.22,
        "tracking_lag": 0.2,
        "wind_sigma": 0.3,
        "wind_tau": 4.0,
        "anchor": 1.0,
        "takeoff_delay": 4.5,
        "land_detect": 5.1,
    },
}


#: autopilot (`Autopilot.name`) -> the profile fitted to its SITL.
FITTED: dict[str, str] = {"ardupilot": "arducopter-sitl", "px4": "px4-sih"}


def with_profile(table: Mapping[str, object]) -> dict[str, object]:
    """A `[vehicle]` table with its profile's keys filled in where it sets none (a table
    without `profile`, or with an unknown one, comes back as it is: the schema reports
    the unknown name)."""
    name = table.get("profile")
    if not isinstance(name, str) or name not in PROFILES:
        return dict(table)
    return {**PROFILES[name], **table}
