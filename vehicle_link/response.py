"""What one vehicle's reports say about its response: the numbers `swarm response` reads off
the manoeuvres it flies (take-off, hover, a velocity step, the setpoints stopping, land),
which the emulator's vehicle profiles are fitted to and checked against.

Every function is pure and takes the vehicle's reported track: times t (s, one clock),
positions p (N, 3; ENU m in the mission frame), velocities v (N, 3; ENU m/s), heights h
(N,; m above the ground, `heights`). A quantity the track never shows is NaN, never a guess.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: The vehicle counts as stopped once its reported position stays within STILL_RADIUS m
#: (horizontally) for STILL_FOR s. Positions, not the reported velocity: PX4 SIH reports
#: 0.3-0.8 m/s for seconds while holding still by its position (its estimator's velocity
#: errors), and drifts about 0.15 m/s in hover.
STILL_RADIUS = 0.3
STILL_FOR = 1.0
#: Fraction of the take-off altitude that counts as reached.
REACHED = 0.95


def _first(mask: NDArray[np.bool_], t: Array) -> float:
    """t at the first True of mask; NaN if none."""
    hits = np.flatnonzero(mask)
    return float(t[hits[0]]) if hits.size else float("nan")


def rise_times(t: Array, v: Array, t0: float, step: Array) -> tuple[float, float]:
    """(t10, t90), s after a velocity step at t0: when the velocity along the step
    (v·ŝ, m/s) first reaches 10 % and 90 % of |step|."""
    size = float(np.linalg.norm(step))
    along = v @ (np.asarray(step, dtype=float) / size)
    after = t >= t0
    return (
        _first(after & (along >= 0.1 * size), t) - t0,
        _first(after & (along >= 0.9 * size), t) - t0,
    )


def mean_rate(t: Array, h: Array, low: float, high: float) -> float:
    """|dh/dt| (m/s) between the first times h crosses `low` and `high` (climbing if
    high > low, descending otherwise): the straight part of a climb or a descent."""
    up = high > low
    t_low = _first(h >= low if up else h <= low, t)
    later = t >= t_low
    t_high = _first(later & (h >= high if up else h <= high), t)
    return abs(high - low) / (t_high - t_low) if t_high > t_low else float("nan")


def takeoff_time(t: Array, h: Array, t0: float, altitude: float) -> float:
    """s from the take-off command at t0 to REACHED of `altitude` m above home."""
    return _first((t >= t0) & (h >= REACHED * altitude), t) - t0


def heights(p: Array) -> Array:
    """m above the first reported position (the vehicle on the ground): ENU z, not the
    reported height above home (PX4 SIH's GLOBAL_POSITION_INT relative_alt jumps by a
    metre between reports)."""
    return p[:, 2] - p[0, 2] if len(p) else np.zeros(0)


def hover_drift(t: Array, p: Array, t0: float, t1: float) -> float:
    """The farthest (m) the vehicle wandered horizontally from where it was at t0, until t1,
    on setpoints that ask it to stay."""
    window = (t >= t0) & (t <= t1)
    if not window.any():
        return float("nan")
    xy = p[window, :2]
    return float(np.max(np.hypot(*(xy - xy[0]).T)))


def still_from(t: Array, p: Array, since: float) -> int | None:
    """The first sample at or after `since` from which the horizontal position stays within
    STILL_RADIUS m for STILL_FOR s (the track reaching that far); None if none."""
    for i in np.flatnonzero(t >= since):
        window = (t >= t[i]) & (t <= t[i] + STILL_FOR)
        if t[-1] < t[i] + STILL_FOR:
            return None
        if np.max(np.hypot(*(p[window, :2] - p[i, :2]).T)) <= STILL_RADIUS:
            return int(i)
    return None


def stop(t: Array, p: Array, t_last: float) -> tuple[float, float]:
    """After the last setpoint at t_last: (s until the vehicle is still (`still_from`), m
    flown horizontally from t_last to there)."""
    i_stop = still_from(t, p, t_last)
    after = np.flatnonzero(t >= t_last)
    if i_stop is None or not after.size:
        return float("nan"), float("nan")
    return float(t[i_stop] - t_last), float(np.hypot(*(p[i_stop, :2] - p[after[0], :2])))


@dataclass(frozen=True)
class Response:
    """The measured response (`swarm response`). Times in s, speeds in m/s, distances in m.

    takeoff_s: take-off command to 95 % of the take-off altitude; climb_rate: over its
    20-80 %; hover_drift: farthest horizontal wander while told to stay; step_t10 /
    step_t90: a horizontal velocity step's 10 % and 90 %; stop_s / stop_distance: from the
    last setpoint (at the step's speed) to stopped; stop_mode: the mode the autopilot is in
    then (its action when setpoints stop); descent_rate: over the landing's 80-20 % of the
    height; land_s: land command to disarmed."""

    takeoff_s: float
    climb_rate: float
    hover_drift: float
    step_t10: float
    step_t90: float
    stop_s: float
    stop_distance: float
    stop_mode: str
    descent_rate: float
    land_s: float

    def as_dict(self) -> dict[str, float | str | None]:
        """The numbers rounded to the millisecond / millimetre; None where not measured."""

        def number(v: float | str) -> float | str | None:
            if isinstance(v, str):
                return v
            return round(v, 3) if np.isfinite(v) else None

        return {k: number(v) for k, v in asdict(self).items()}
