"""The agent's failsafe chain (issue #4), as pure decisions on message ages and on what
the vehicle reports when its link comes back.

    vehicle heartbeat older than heartbeat_timeout        -> "link-lost" (keep retrying)
    no formation command for t_lost since the command     -> lost_action: land, rtl or hold
      or the launch, whichever is later
    operator hold                                         -> hold position
    no valid own position for t_position                  -> hold position
    formation command fresh (age <= t_cmd)                -> fly the formation
    command older than t_cmd                              -> hold position (zero velocity,
                                                             setpoints keep streaming)

A command that comes back resumes the formation. Times are seconds on the bus clock.
When the heartbeat comes back, `after_reconnect` says how the agent takes the vehicle over
again: a vehicle that was flying and is now on the ground disarmed (a restarted autopilot)
is launched again; one still in the air gets its setpoints again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from vehicle_link.laws.checks import require_positive


class Phase(StrEnum):
    """Where the agent is with its vehicle."""

    GROUND = "ground"  # on the ground, waiting for its launch
    LAUNCHING = "launching"  # arming and taking off
    FLYING = "flying"  # setpoints stream: the formation, or a hold
    LANDING = "landing"  # the autopilot flies its own LAND or RTL: no setpoints


class Resume(StrEnum):
    """What the agent does when the vehicle's heartbeat is back."""

    WAIT = "wait"  # on the ground as before: wait for the launch, as at start
    LAUNCH = "launch"  # it was flying and is on the ground now: arm, take off, join
    RESUME = "resume"  # still in the air: stream setpoints again
    LEAVE = "leave"  # it was landing: the autopilot goes on with it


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
    """t_cmd, t_lost, heartbeat_timeout, t_position in s; lost_action one of land, rtl,
    hold. t_position: the own position's age (since the last valid GLOBAL_POSITION_INT)
    beyond which the formation law is not flown on it."""

    t_cmd: float = 1.0
    t_lost: float = 10.0
    heartbeat_timeout: float = 3.0
    lost_action: str = "land"
    t_position: float = 1.0

    def __post_init__(self) -> None:
        require_positive(self, "t_cmd", "t_lost", "heartbeat_timeout", "t_position")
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


def _age(now: float, then: float | None) -> float:
    return math.inf if then is None else now - then


def decide(
    now: float,
    last_command: float | None,
    last_heartbeat: float | None,
    params: FailsafeParams,
    *,
    held: bool = False,
    launched: float | None = None,
    last_position: float | None = None,
) -> Decision:
    """The failsafe decision at time `now` given the arrival times of the last formation
    command and of the last vehicle heartbeat (None: never), whether an operator asked for
    a hold, when the vehicle was launched and when its last valid position arrived (None:
    not known)."""
    heartbeat_age = _age(now, last_heartbeat)
    if heartbeat_age > params.heartbeat_timeout:
        return Decision(Action.LINK_LOST, f"no vehicle heartbeat for {heartbeat_age:.1f} s")
    command_age = _age(now, last_command)
    if min(command_age, _age(now, launched)) > params.t_lost:
        what = "never received" if last_command is None else f"lost for {command_age:.1f} s"
        return Decision(Action(params.lost_action), f"formation command {what}")
    if held:
        return Decision(Action.HOLD, "operator hold")
    if last_position is not None and now - last_position > params.t_position:
        return Decision(Action.HOLD, f"no valid position for {now - last_position:.1f} s")
    if command_age <= params.t_cmd:
        return Decision(Action.FORMATION, "formation command fresh")
    if last_command is None:
        return Decision(Action.HOLD, "no formation command yet")
    return Decision(Action.HOLD, f"no formation command for {command_age:.1f} s")


def after_reconnect(phase: Phase, armed: bool, airborne: bool) -> Resume:
    """How to take the vehicle over again once its heartbeat is back, from the agent's phase
    when the link was lost and the vehicle's state now."""
    if phase is Phase.LANDING:
        return Resume.LEAVE
    if phase is Phase.GROUND:
        return Resume.WAIT
    return Resume.RESUME if armed and airborne else Resume.LAUNCH
