"""The agent's failsafe chain (issue #4), as a pure decision on message ages.

    vehicle heartbeat older than heartbeat_timeout        -> "link-lost" (keep retrying)
    formation command fresh (age <= t_cmd)                -> fly the formation
    command older than t_cmd                              -> hold position (zero velocity,
                                                             setpoints keep streaming)
    command older than t_lost (or never received)         -> lost_action: land, rtl or hold

A command that comes back resumes the formation. Times are seconds on the bus clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from vehicle_link.laws.checks import require_positive


class Action(StrEnum):
    FORMATION = "formation"
    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"
    LINK_LOST = "link-lost"


#: The bus status published for each action.
STATUS_OF = {
    Action.FORMATION: "flying",
    Action.HOLD: "holding",
    Action.LAND: "landing",
    Action.RTL: "landing",
    Action.LINK_LOST: "link-lost",
}
LOST_ACTIONS = ("land", "rtl", "hold")


@dataclass(frozen=True)
class FailsafeParams:
    """t_cmd, t_lost, heartbeat_timeout in s; lost_action one of land, rtl, hold."""

    t_cmd: float = 1.0
    t_lost: float = 10.0
    heartbeat_timeout: float = 3.0
    lost_action: str = "land"

    def __post_init__(self) -> None:
        require_positive(self, "t_cmd", "t_lost", "heartbeat_timeout")
        if self.t_lost <= self.t_cmd:
            raise ValueError(f"t_lost: must exceed t_cmd ({self.t_cmd} s), got {self.t_lost}")
        if self.lost_action not in LOST_ACTIONS:
            raise ValueError(f"lost_action: one of {', '.join(LOST_ACTIONS)}")


@dataclass(frozen=True)
class Decision:
    """What the agent does now, and why (for the log and the status event)."""

    action: Action
    reason: str

    @property
    def status(self) -> str:
        return STATUS_OF[self.action]


def decide(
    now: float,
    last_command: float | None,
    last_heartbeat: float | None,
    params: FailsafeParams,
) -> Decision:
    """The failsafe decision at time `now` given the arrival times of the last formation
    command and of the last vehicle heartbeat (None: never)."""
    heartbeat_age = math.inf if last_heartbeat is None else now - last_heartbeat
    if heartbeat_age > params.heartbeat_timeout:
        return Decision(Action.LINK_LOST, f"no vehicle heartbeat for {heartbeat_age:.1f} s")
    command_age = math.inf if last_command is None else now - last_command
    if command_age <= params.t_cmd:
        return Decision(Action.FORMATION, "formation command fresh")
    if command_age <= params.t_lost:
        return Decision(Action.HOLD, f"no formation command for {command_age:.1f} s")
    what = "never received" if last_command is None else f"lost for {command_age:.1f} s"
    return Decision(Action(params.lost_action), f"formation command {what}")
