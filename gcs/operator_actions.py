"""Operator actions (arm-takeoff, start, hold, land, rtl) for all or some vehicles: the
ActionRequest publisher, the confirmation question, how an agent's status event answers a
request and which answer is its outcome, and the live view's key bindings with their y/n
confirmation (the quit key's too, while a vehicle is airborne).

Every action changes how aircraft move, so every one is confirmed (or `--yes` in scripts).
An agent answers a request with a StatusEvent whose detail starts with the action's name
(e.g. "land: MAV_RESULT 0"); the words of its outcome are vehicle_link.action_decisions'.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Final

from vehicle_link.action_decisions import REFUSED, UNDER_WAY
from vehicle_link.bus import keys
from vehicle_link.bus.schema import ActionRequest, StatusEvent, VehicleState, bus_clock
from vehicle_link.bus.zenoh_io import Bus

log = logging.getLogger(__name__)

#: Live-view keys of the actions (for every vehicle of the mission).
ACTION_KEYS: Final = {"t": "arm-takeoff", "s": "start", "h": "hold", "l": "land", "r": "rtl"}
#: The live view's quit key, and its pending question while a vehicle is airborne (never sent).
QUIT_KEY: Final = "q"
QUIT: Final = "quit"
#: Agent statuses of a vehicle that is (or may be) off the ground; an armed one counts too.
AIRBORNE_STATUSES: Final = ("taking-off", "staging", "flying", "holding", "landing")


def addressed_text(vehicles: Sequence[int], n_all: int) -> str:
    """ "vehicles 2, 3", "vehicle 2" or "all 4 vehicles" (empty `vehicles`: all n_all)."""
    if not vehicles:
        return f"all {n_all} vehicle{'s' if n_all != 1 else ''}"
    ids = ", ".join(str(v) for v in sorted(vehicles))
    return f"vehicle{'s' if len(vehicles) > 1 else ''} {ids}"


def question(action: str, vehicles: Sequence[int], n_all: int, mission: str) -> str:
    """The confirmation question, e.g. "land all 4 vehicles of mission paper-1? [y/N]"."""
    return f"{action} {addressed_text(vehicles, n_all)} of mission {mission}? [y/N]"


def answers(request: ActionRequest, event: StatusEvent) -> bool:
    """Whether an agent's status event answers the request: it is from an addressed vehicle
    and its detail starts with the action's name as a word ("land: ...", not "landed").
    The caller takes only events that arrived after the request was sent."""
    pattern = rf"{re.escape(request.action)}(?![\w-])"
    return request.applies_to(event.id) and re.match(pattern, event.detail) is not None


@dataclass(frozen=True)
class Outcome:
    """An agent's last word on a request: `done`, or refused; `detail` is its outcome text
    (the reason of a refusal)."""

    done: bool
    detail: str


def outcome(request: ActionRequest, event: StatusEvent) -> Outcome | None:
    """The outcome an answer tells (the text after "ACTION from ORIGIN: "), or None when the
    event is no answer or arm-takeoff's UNDER_WAY, after which its outcome follows."""
    if not answers(request, event):
        return None
    text = event.detail.partition(": ")[2]
    if text == UNDER_WAY:
        return None
    return Outcome(re.search(rf"\b{REFUSED}\b", text) is None, text)


def airborne(states: Iterable[VehicleState]) -> tuple[int, ...]:
    """Ids of the vehicles that may be off the ground: armed, or in an AIRBORNE_STATUSES."""
    return tuple(s.id for s in states if s.armed or s.status in AIRBORNE_STATUSES)


def quit_question(n_airborne: int) -> str:
    """The live view's question before it quits with vehicles in the air."""
    they = f"{n_airborne} vehicle{'s are' if n_airborne != 1 else ' is'}"
    return f"quit? {they} airborne and get no more commands [y/N]"


class ActionPublisher:
    """Publishes ActionRequests on the mission's action key, numbered from 1."""

    def __init__(
        self, bus: Bus, mission: str, origin: str, clock: Callable[[], float] = bus_clock
    ) -> None:
        self.bus, self.origin, self.clock = bus, origin, clock
        self.key = keys.action(mission)
        self._seq = 0

    def send(self, action: str, vehicles: Sequence[int] = ()) -> ActionRequest:
        """Publish one request (vehicles empty: every agent); returns what was sent."""
        self._seq += 1
        request = ActionRequest(
            t=self.clock(),
            seq=self._seq,
            action=action,
            vehicles=tuple(sorted(set(vehicles))),
            origin=self.origin,
        )
        self.bus.publish(self.key, request)
        log.info("action %s for %s (request %d)", action, request.vehicles or "all", request.seq)
        return request


@dataclass(frozen=True)
class KeyPrompt:
    """The live view's action line: `pending` is the action awaiting y/n (None: none),
    `message` the latest outcome shown when nothing is pending."""

    pending: str | None = None
    message: str = ""


def on_key(prompt: KeyPrompt, key: str, airborne: bool = False) -> tuple[KeyPrompt, str | None]:
    """The prompt after a key press, and what to do now: the action to send (confirmed with
    y), QUIT, or None. An action key asks for confirmation, as does QUIT_KEY while a vehicle
    is `airborne` (else it quits at once); y confirms, any other key cancels."""
    if prompt.pending is None:
        if key == QUIT_KEY:
            return (KeyPrompt(pending=QUIT), None) if airborne else (prompt, QUIT)
        action = ACTION_KEYS.get(key.lower())
        return (KeyPrompt(pending=action), None) if action else (prompt, None)
    if key.lower() == "y":
        if prompt.pending == QUIT:
            return KeyPrompt(), QUIT
        return KeyPrompt(message=f"sent {prompt.pending}"), prompt.pending
    return KeyPrompt(message=f"{prompt.pending} cancelled"), None
