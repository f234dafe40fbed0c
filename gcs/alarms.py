"""The ground station's alarms: what an operator must see at once, from the station's
snapshot (`alarms_in`, a pure function) and raised or cleared as it changes (`AlarmLog`,
which logs each change).

An alarm has a stable key (the same condition keeps its key while its numbers change) and a
one-line text. A vehicle's status is its latest word: its state's, or a newer status
event's (an agent that lost its autopilot says so in an event, then has no position to
publish). Raised, per the mission's `[alarms]` (`AlarmConfig`):

- battery/I: vehicle I's remaining charge below `battery`;
- link/I: nothing heard from vehicle I for `link_timeout` s while it was airborne;
- autopilot/I: vehicle I's agent says it lost its autopilot (status link-lost);
- held/I: vehicle I is held where it is (status holding: its commands stopped, or the
  operator held it);
- failsafe/I: vehicle I flies in another mode than its agent's (status override: the
  autopilot's failsafe or a pilot), or was disarmed in flight;
- behind/I: vehicle I's agent missed over MISSED_LIMIT of its control deadlines in the
  last BEHIND_WINDOW s (its process did not run in time: what makes a run degraded);
- rate: the formation commands sent at under `rate_floor` of the station's command rate,
  once the rate window is full.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

from gcs.keeping_up import MISSED_LIMIT
from vehicle_link.mission.schema import AlarmConfig

if TYPE_CHECKING:  # the station holds an AlarmLog: no import at run time
    from gcs.station import StationSnapshot

log = logging.getLogger(__name__)

#: Agent statuses in which a vehicle is in the air (a lost link then matters).
AIRBORNE = ("taking-off", "staging", "flying", "holding", "landing", "override")
#: s over which an agent's missed control deadlines are judged (against MISSED_LIMIT, the
#: share past which a run is degraded).
BEHIND_WINDOW = 5.0
#: What the agent's status event says of a disarm it did not ask for.
DISARMED = "disarmed by the autopilot"


@dataclass(frozen=True)
class Alarm:
    """key: stable id of the condition ("battery/3"); text: what the operator reads."""

    key: str
    text: str


def alarms_in(
    snap: StationSnapshot, config: AlarmConfig, missed: dict[int, float] | None = None
) -> tuple[Alarm, ...]:
    """The alarms of a snapshot, sorted by key. missed: each vehicle's share of its control
    deadlines missed over the last BEHIND_WINDOW s (`AlarmLog`; none: not judged)."""
    newest = {event.id: event for event in snap.events}  # events come oldest first
    out: list[Alarm] = []
    for state in snap.states:
        vid = state.id
        age = snap.t - state.t
        event = newest.get(vid)
        status = event.status if event is not None and event.t >= state.t else state.status
        if state.battery is not None and state.battery < config.battery:
            out.append(
                Alarm(
                    f"battery/{vid}",
                    f"vehicle {vid} battery {state.battery:.0%}, under {config.battery:.0%}",
                )
            )
        if status == "link-lost":
            out.append(Alarm(f"autopilot/{vid}", f"vehicle {vid}'s agent lost its autopilot link"))
        if age >= config.link_timeout and status in (*AIRBORNE, "link-lost"):
            out.append(Alarm(f"link/{vid}", f"vehicle {vid} silent for {age:.1f} s ({status})"))
        if status == "holding":
            out.append(Alarm(f"held/{vid}", f"vehicle {vid} held in place ({state.mode})"))
        if status == "override":
            out.append(
                Alarm(
                    f"failsafe/{vid}",
                    f"vehicle {vid} flown by its autopilot or a pilot in {state.mode}",
                )
            )
        elif status == "landed" and event is not None and DISARMED in event.detail:
            out.append(Alarm(f"failsafe/{vid}", f"vehicle {vid} disarmed by its autopilot"))
        share = (missed or {}).get(vid, 0.0)
        if share > MISSED_LIMIT:
            out.append(
                Alarm(
                    f"behind/{vid}",
                    f"vehicle {vid}'s agent missed {share:.0%} of its control deadlines "
                    f"over {BEHIND_WINDOW:g} s (its process did not run in time)",
                )
            )
    if snap.commands_sent >= snap.rate and snap.command_rate < config.rate_floor * snap.rate:
        out.append(
            Alarm(
                "rate",
                f"commands at {snap.command_rate:.1f} Hz, under "
                f"{config.rate_floor:.0%} of {snap.rate:g} Hz",
            )
        )
    return tuple(sorted(out, key=lambda a: a.key))


class AlarmLog:
    """The alarms active now, updated from each snapshot; every raise and clear is logged
    (WARNING "alarm: TEXT", INFO "alarm cleared: TEXT") and counted. setpoint_rate (Hz):
    the agents' control rate, against which their missed deadlines are judged."""

    def __init__(self, config: AlarmConfig, setpoint_rate: float) -> None:
        self.config = config
        self.setpoint_rate = setpoint_rate
        self.active: dict[str, Alarm] = {}
        self.raised = 0
        self._missed: dict[int, deque[tuple[float, int]]] = {}  # vid -> (t, missed) s, count

    def update(self, snap: StationSnapshot) -> tuple[Alarm, ...]:
        """The alarms of this snapshot (logging what changed since the last one)."""
        now = alarms_in(snap, self.config, self._missed_shares(snap))
        current = {a.key: a for a in now}
        for key in self.active.keys() - current.keys():
            log.info("alarm cleared: %s", self.active[key].text)
        for key in current.keys() - self.active.keys():
            self.raised += 1
            log.warning("alarm: %s", current[key].text)
        self.active = current
        return now

    def _missed_shares(self, snap: StationSnapshot) -> dict[int, float]:
        """Each vehicle's deadlines missed over the last BEHIND_WINDOW s of snapshots, as a
        share of those due (none until half a window is known; a restarted agent, whose
        count fell, starts again)."""
        shares: dict[int, float] = {}
        for state in snap.states:
            trail = self._missed.setdefault(state.id, deque())
            if trail and state.missed < trail[-1][1]:
                trail.clear()
            trail.append((snap.t, state.missed))
            while trail[0][0] < snap.t - BEHIND_WINDOW:
                trail.popleft()
            span = snap.t - trail[0][0]
            if span >= BEHIND_WINDOW / 2:
                shares[state.id] = (state.missed - trail[0][1]) / (span * self.setpoint_rate)
        return shares
