"""The ground station's alarms: what an operator must see at once, from the station's
snapshot (`alarms_in`, a pure function) and raised or cleared as it changes (`AlarmLog`,
which logs each change).

An alarm has a stable key (the same condition keeps its key while its numbers change) and a
one-line text. Raised, per the mission's `[alarms]` (`AlarmConfig`):

- battery/I: vehicle I's remaining charge below `battery`;
- link/I: nothing heard from vehicle I for `link_timeout` s while it was airborne, or its
  agent says it lost its autopilot (status link-lost);
- held/I: vehicle I is held where it is (status holding: its commands stopped, or the
  operator held it);
- failsafe/I: vehicle I flies in another mode than its agent's (status override: the
  autopilot's failsafe or a pilot), or was disarmed in flight;
- behind/I: vehicle I's agent missed control deadlines since the last snapshot (its process
  did not run in time: a degraded run);
- rate: the formation commands sent at under `rate_floor` of the station's command rate,
  once the rate window is full.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

from vehicle_link.mission.schema import AlarmConfig

if TYPE_CHECKING:  # the station holds an AlarmLog: no import at run time
    from gcs.station import StationSnapshot

log = logging.getLogger(__name__)

#: Agent statuses in which a vehicle is in the air (a lost link then matters).
AIRBORNE = ("taking-off", "staging", "flying", "holding", "landing", "override")


@dataclass(frozen=True)
class Alarm:
    """key: stable id of the condition ("battery/3"); text: what the operator reads."""

    key: str
    text: str


def alarms_in(
    snap: StationSnapshot, config: AlarmConfig, missed_before: dict[int, int] | None = None
) -> tuple[Alarm, ...]:
    """The alarms of a snapshot, sorted by key. missed_before: each vehicle's `missed`
    count at the previous snapshot (none: deadlines are not judged)."""
    out: list[Alarm] = []
    for state in snap.states:
        vid = state.id
        age = snap.t - state.t
        if state.battery is not None and state.battery < config.battery:
            out.append(
                Alarm(
                    f"battery/{vid}",
                    f"vehicle {vid} battery {state.battery:.0%}, under {config.battery:.0%}",
                )
            )
        if state.status == "link-lost":
            out.append(Alarm(f"link/{vid}", f"vehicle {vid}'s agent lost its autopilot link"))
        elif age >= config.link_timeout and state.status in AIRBORNE:
            out.append(
                Alarm(f"link/{vid}", f"vehicle {vid} silent for {age:.1f} s ({state.status})")
            )
        if state.status == "holding":
            out.append(Alarm(f"held/{vid}", f"vehicle {vid} held in place ({state.mode})"))
        if state.status == "override":
            out.append(
                Alarm(
                    f"failsafe/{vid}",
                    f"vehicle {vid} flown by its autopilot or a pilot in {state.mode}",
                )
            )
        elif state.status == "landed" and _disarmed_in_flight(snap, vid):
            out.append(Alarm(f"failsafe/{vid}", f"vehicle {vid} disarmed by its autopilot"))
        if missed_before is not None and state.missed > missed_before.get(vid, state.missed):
            late = state.missed - missed_before[vid]
            out.append(
                Alarm(
                    f"behind/{vid}",
                    f"vehicle {vid}'s agent missed {late} control deadlines (it fell behind)",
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


def _disarmed_in_flight(snap: StationSnapshot, vid: int) -> bool:
    """Whether the latest status event of vehicle vid says its autopilot disarmed it."""
    for event in reversed(snap.events):
        if event.id == vid:
            return "disarmed by the autopilot" in event.detail
    return False


class AlarmLog:
    """The alarms active now, updated from each snapshot; every raise and clear is logged
    (WARNING "alarm: TEXT", INFO "alarm cleared: TEXT") and counted."""

    def __init__(self, config: AlarmConfig) -> None:
        self.config = config
        self.active: dict[str, Alarm] = {}
        self.raised = 0
        self._missed: dict[int, int] | None = None

    def update(self, snap: StationSnapshot) -> tuple[Alarm, ...]:
        """The alarms of this snapshot (logging what changed since the last one)."""
        now = alarms_in(snap, self.config, self._missed)
        self._missed = {s.id: s.missed for s in snap.states}
        current = {a.key: a for a in now}
        for key in self.active.keys() - current.keys():
            log.info("alarm cleared: %s", self.active[key].text)
        for key in current.keys() - self.active.keys():
            self.raised += 1
            log.warning("alarm: %s", current[key].text)
        self.active = current
        return now
