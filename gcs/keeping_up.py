"""Whether a run kept up with its own clock, from the bus log alone: each agent publishes
one state per control step, with the count of control deadlines its loop has passed
without a step (`missed`), and numbers everything it publishes (`seq`, one sequence for its
states, observations and status events); the ground station's formation commands carry
their times. Over the metrics window [start, end] (bus UTC s):

- steps_per_s (per vehicle): states received per second, from the window's first state
  to its last;
- missed_fraction: deadlines missed (the advance of `missed`, across an agent's restart)
  over the deadlines of the window (length × rate);
- lost_fraction: messages the agent published (its seq advanced) but the ground station
  never received, over those published, counted per life of the agent (a restarted agent
  numbers from 1 again: its states' seq falls);
- mavlink_lost_fraction (per vehicle): the messages its agent's MAVLink link missed, by
  the gaps in the senders' sequence numbers (`mavlink_lost`), over those sent (missed and
  `mavlink_received`), advanced over the window, across reconnections;
- hold_max (per vehicle): the longest time between two of its states across which its
  `missed` advanced, i.e. its loop held the setpoints because its process did not run (a
  gap without missed deadlines is a bus loss, counted in lost_fraction);
- command_gap_max: the longest time between two formation commands (s).

A run is degraded when any vehicle steps under RATE_FLOOR of the setpoint rate, misses
over MISSED_LIMIT of its deadlines, holds its setpoints HOLD_LIMIT s or more, or loses over
LOST_LIMIT of its messages on the bus or of its autopilot's on MAVLink; or when the
commands stop for COMMAND_GAP s or more. A missed deadline is the agent's own lateness (its
process did not run in time), not a MAVLink or bus loss.
"""

from __future__ import annotations

import itertools
from bisect import bisect_right
from collections.abc import Sequence
from typing import Any

from vehicle_link.bus.schema import FormationCommand, VehicleState

#: Fractions of the setpoint rate, of the deadlines and of the states past which a run is
#: degraded, and the longest gap between formation commands it may have (s).
RATE_FLOOR = 0.9
MISSED_LIMIT = 0.05
LOST_LIMIT = 0.05
COMMAND_GAP = 0.5
#: The longest hold of an agent's setpoints a run may have (s): PX4's offboard loss timeout
#: by default (COM_OF_LOSS_T), and the stall the agent itself reports.
HOLD_LIMIT = 0.5


def vehicle_timing(
    states: Sequence[VehicleState],
    published: Sequence[tuple[float, int]],
    start: float,
    end: float,
    rate: float,
) -> dict[str, float] | None:
    """steps_per_s, missed_fraction and lost_fraction of one vehicle over [start, end] at
    the setpoint rate (Hz), from its states (in arrival order) and the (t, seq) of every
    message it published that was received; None with fewer than two states in the
    window."""
    window = [s for s in states if start <= s.t <= end]
    if len(window) < 2 or end <= start:
        return None
    pairs = list(itertools.pairwise(window))
    restarts = [b.t for a, b in pairs if b.seq < a.seq]
    holds = [b.t - a.t for a, b in pairs if b.missed > a.missed and b.seq > a.seq]
    sent = received = 0
    for life in _lives([(t, seq) for t, seq in published if start <= t <= end], restarts):
        sent += max(life) - min(life) + 1
        received += len(life)
    return {
        "steps_per_s": (len(window) - 1) / max(window[-1].t - window[0].t, 1e-9),
        "missed_fraction": _advance([s.missed for s in window]) / ((end - start) * rate),
        "lost_fraction": (sent - received) / sent if sent else 0.0,
        "hold_max": max(holds, default=0.0),
        "mavlink_lost_fraction": _share(
            _advance([s.mavlink_lost for s in window]),
            _advance([s.mavlink_received for s in window]),
        ),
    }


def _share(lost: int, received: int) -> float:
    """lost over lost + received (0 when nothing was sent)."""
    return lost / (lost + received) if lost + received else 0.0


def _lives(published: Sequence[tuple[float, int]], restarts: Sequence[float]) -> list[set[int]]:
    """The seqs received of each life of an agent: its messages (t, seq) split at the
    times its restarted lives began (the first state of each, ascending)."""
    lives: list[set[int]] = [set() for _ in range(len(restarts) + 1)]
    for t, seq in published:
        lives[bisect_right(restarts, t)].add(seq)
    return [life for life in lives if life]


def _advance(counts: Sequence[int]) -> int:
    """How far a running count advanced over its samples, across restarts of its counter
    (an agent restarted counts again from 0)."""
    return sum(b - a if b >= a else b for a, b in itertools.pairwise(counts))


def command_gap_max(commands: Sequence[FormationCommand], start: float, end: float) -> float:
    """The longest time between two formation commands within [start, end] (s), the ends
    of the window included (no command at all: the whole window)."""
    times = [start, *sorted(c.t for c in commands if start <= c.t <= end), end]
    return max(b - a for a, b in itertools.pairwise(times))


def timing_metrics(
    states: dict[int, list[VehicleState]],
    published: dict[int, list[tuple[float, int]]],
    commands: Sequence[FormationCommand],
    start: float,
    end: float,
    rate: float,
) -> dict[str, Any]:
    """The run's timing over [start, end] (bus UTC s) at the setpoint rate (Hz), from each
    vehicle's states and the (t, seq) of all it published (`vehicle_timing`, by vehicle id
    as a string), their worst values over the vehicles, command_gap_max, and `degraded`:
    one reason per threshold passed (empty when the run kept up)."""
    per_vehicle = {
        str(vid): timing
        for vid, trail in sorted(states.items())
        if (timing := vehicle_timing(trail, published.get(vid, []), start, end, rate)) is not None
    }
    gap = command_gap_max(commands, start, end)
    worst: dict[str, float | None] = dict.fromkeys(
        (
            "steps_per_s_min",
            "missed_fraction_max",
            "lost_fraction_max",
            "hold_max",
            "mavlink_lost_fraction_max",
        )
    )
    reasons: list[str] = []
    if per_vehicle:
        rows = per_vehicle.items()
        slowest = min(rows, key=lambda r: r[1]["steps_per_s"])
        latest = max(rows, key=lambda r: r[1]["missed_fraction"])
        lossiest = max(rows, key=lambda r: r[1]["lost_fraction"])
        held = max(rows, key=lambda r: r[1]["hold_max"])
        unheard = max(rows, key=lambda r: r[1]["mavlink_lost_fraction"])
        worst = {
            "steps_per_s_min": slowest[1]["steps_per_s"],
            "missed_fraction_max": latest[1]["missed_fraction"],
            "lost_fraction_max": lossiest[1]["lost_fraction"],
            "hold_max": held[1]["hold_max"],
            "mavlink_lost_fraction_max": unheard[1]["mavlink_lost_fraction"],
        }
        if slowest[1]["steps_per_s"] < RATE_FLOOR * rate:
            reasons.append(
                f"vehicle {slowest[0]}'s control loop stepped at "
                f"{slowest[1]['steps_per_s']:.1f} Hz, under {RATE_FLOOR:.0%} of {rate:g} Hz"
            )
        if latest[1]["missed_fraction"] > MISSED_LIMIT:
            reasons.append(
                f"vehicle {latest[0]}'s agent missed {latest[1]['missed_fraction']:.1%} of "
                f"its control deadlines (its process did not run in time)"
            )
        if held[1]["hold_max"] >= HOLD_LIMIT:
            reasons.append(
                f"vehicle {held[0]}'s agent held its setpoints for {held[1]['hold_max']:.2f} s "
                "(its process did not run in time)"
            )
        if lossiest[1]["lost_fraction"] > LOST_LIMIT:
            reasons.append(
                f"{lossiest[1]['lost_fraction']:.1%} of vehicle {lossiest[0]}'s messages "
                "were lost on the bus"
            )
        if unheard[1]["mavlink_lost_fraction"] > LOST_LIMIT:
            reasons.append(
                f"{unheard[1]['mavlink_lost_fraction']:.1%} of the MAVLink messages to vehicle "
                f"{unheard[0]}'s agent were lost on its link"
            )
    if gap >= COMMAND_GAP:
        reasons.append(f"no formation command for {gap:.2f} s")
    return {"per_vehicle": per_vehicle, **worst, "command_gap_max": gap, "degraded": reasons}
