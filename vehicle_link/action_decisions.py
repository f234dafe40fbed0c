"""Operator actions (`ActionRequest`, issue #5) as pure decisions: which requests an agent
acts on, and what each one does in the agent's current phase.

An agent acts on a request once (requests are told apart by their (t, seq)), only if the
request is for it, and only while it is fresh (at most `max_age` s old on the bus clock,
so a request that waited out a link loss or a restart is not replayed):

    arm-takeoff  on the ground            -> arm, take off, join the formation
    start        launching or flying      -> fly the formation (ends an operator hold)
    hold         launching or flying      -> hold position until `start`
    land, rtl    off the ground           -> the autopilot's LAND / RTL
    anything else                         -> refused, with the reason

The agent answers with a StatusEvent whose detail is "ACTION from ORIGIN: OUTCOME". An
outcome with REFUSED in it failed (the reason follows it); UNDER_WAY is arm-takeoff's first
answer (arming, then the climb: "launched, ..." or "... refused, ..." follows); any other
outcome says the action was done.
"""

from __future__ import annotations

from collections.abc import Set
from dataclasses import dataclass
from enum import StrEnum
from typing import Final

from vehicle_link.bus.schema import ActionRequest
from vehicle_link.failsafe import Phase

#: Requests older than this (s) are ignored.
MAX_AGE = 5.0

#: The word of an answer that failed, and arm-takeoff's answer while it arms and climbs.
REFUSED: Final = "refused"
UNDER_WAY: Final = "arming"

RequestKey = tuple[float, int]


class Step(StrEnum):
    """What the agent does for a request."""

    LAUNCH = "launch"
    FLY = "fly"
    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"
    REFUSE = "refuse"


@dataclass(frozen=True)
class Response:
    step: Step
    reason: str = ""


def key(request: ActionRequest) -> RequestKey:
    return (request.t, request.seq)


def screen(
    request: ActionRequest,
    vehicle_id: int,
    now: float,
    seen: Set[RequestKey],
    max_age: float = MAX_AGE,
) -> str | None:
    """None if the agent acts on the request, else why it does not."""
    if not request.applies_to(vehicle_id):
        return "for other vehicles"
    if key(request) in seen:
        return "already acted on"
    if now - request.t > max_age:
        return f"{now - request.t:.1f} s old"
    return None


def remember(
    seen: Set[RequestKey], request: ActionRequest, now: float, max_age: float = MAX_AGE
) -> frozenset[RequestKey]:
    """`seen` with the request added and the keys too old to be acted on anyway dropped."""
    return frozenset(k for k in seen if now - k[0] <= max_age) | {key(request)}


_STEPS = {"start": Step.FLY, "hold": Step.HOLD, "land": Step.LAND, "rtl": Step.RTL}


def respond(action: str, phase: Phase) -> Response:
    """What `action` does in `phase`."""
    if action == "arm-takeoff":
        if phase is Phase.GROUND:
            return Response(Step.LAUNCH)
        return Response(Step.REFUSE, f"not on the ground ({phase})")
    if action in ("start", "hold"):
        if phase in (Phase.LAUNCHING, Phase.FLYING):
            return Response(_STEPS[action])
        return Response(Step.REFUSE, f"not flying ({phase})")
    if action in ("land", "rtl"):
        if phase is not Phase.GROUND:
            return Response(_STEPS[action])
        return Response(Step.REFUSE, "on the ground")
    return Response(Step.REFUSE, f"unknown action {action!r}")
