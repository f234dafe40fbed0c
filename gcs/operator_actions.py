"""Operator actions (arm-takeoff, start, hold, land, rtl) for all or some vehicles: the
ActionRequest publisher, the confirmation question, how an agent's status event answers a
request and which answer is its outcome (`ActionLog` keeps the outcomes of the latest
requests), and the live view's key bindings: the vehicle selection (an id typed then Enter
toggles it, `a` selects all again) and the actions on it with their y/n confirmation (the
quit key's too, while a vehicle is airborne).

Every action changes how aircraft move, so every one is confirmed (or `--yes` in scripts).
An agent answers a request with a StatusEvent whose detail starts with the action's name
(e.g. "land: MAV_RESULT 0"); the words of its outcome are vehicle_link.action_decisions'.
"""

from __future__ import annotations

import logging
import re
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Final

from vehicle_link.action_decisions import REFUSED, UNDER_WAY
from vehicle_link.bus import keys
from vehicle_link.bus.schema import MAX_ID, ActionRequest, StatusEvent, VehicleState, bus_clock
from vehicle_link.bus.zenoh_io import Bus

log = logging.getLogger(__name__)

#: Live-view keys of the actions (for every vehicle of the mission).
ACTION_KEYS: Final = {"t": "arm-takeoff", "s": "start", "h": "hold", "l": "land", "r": "rtl"}
#: The live view's quit key, and its pending question while a vehicle is airborne (never sent).
QUIT_KEY: Final = "q"
QUIT: Final = "quit"
#: The live view's selection keys: digits type a vehicle id, Enter toggles it in the
#: selection, ALL_KEY empties it (every vehicle), Escape or Backspace forgets the digits.
ALL_KEY: Final = "a"
ENTER_KEYS: Final = ("\r", "\n")
FORGET_KEYS: Final = ("\x1b", "\x7f", "\b")
ID_DIGITS: Final = len(str(MAX_ID))
#: Requests whose outcomes an ActionLog keeps.
KEPT_REQUESTS = 8
#: Agent statuses of a vehicle that is (or may be) off the ground; an armed one counts too.
AIRBORNE_STATUSES: Final = ("taking-off", "staging", "flying", "holding", "landing")


def addressed_text(vehicles: Sequence[int], n_all: int) -> str:
    """ "vehicles 2, 3", "vehicle 2" or "all 4 vehicles" (empty `vehicles`: all n_all)."""
    if not vehicles:
        return f"all {n_all} vehicle{'s' if n_all != 1 else ''}"
    ids = ", ".join(str(v) for v in sorted(vehicles))
    return f"vehicle{'s' if len(vehicles) > 1 else ''} {ids}"


def addressed_ids(vehicles: Sequence[int], known: Iterable[int], n_vehicles: int) -> set[int]:
    """The ids a request for `vehicles` addresses: those, or (empty) every vehicle of the
    mission (1..n_vehicles) and every other one `known` (heard of on the bus)."""
    return set(vehicles) or {*range(1, n_vehicles + 1), *known}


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
    `message` the latest outcome shown when nothing is pending, `selected` the vehicle ids
    the actions are for (empty: every vehicle), `typed` the digits of an id being typed."""

    pending: str | None = None
    message: str = ""
    selected: tuple[int, ...] = ()
    typed: str = ""


def _select(prompt: KeyPrompt, key: str) -> KeyPrompt | None:
    """The prompt after a selection key, None if `key` is none."""
    if key.isdigit() and key.isascii():
        return replace(prompt, typed=(prompt.typed + key)[-ID_DIGITS:])
    if key in FORGET_KEYS:
        return replace(prompt, typed="")
    if key in ENTER_KEYS:
        if not prompt.typed:
            return prompt
        vid = int(prompt.typed)
        if not 1 <= vid <= MAX_ID:
            return replace(prompt, typed="", message=f"no vehicle {vid}: ids are 1..{MAX_ID}")
        picked = set(prompt.selected) ^ {vid}
        return replace(prompt, typed="", message="", selected=tuple(sorted(picked)))
    if key == ALL_KEY:
        return replace(prompt, typed="", message="", selected=())
    return None


def on_key(prompt: KeyPrompt, key: str, airborne: bool = False) -> tuple[KeyPrompt, str | None]:
    """The prompt after a key press, and what to do now: the action to send for
    `prompt.selected` (confirmed with y), QUIT, or None. Selection keys (`_select`) change
    the selection; an action key asks for confirmation, as does QUIT_KEY while a vehicle is
    `airborne` (else it quits at once); y confirms, any other key cancels."""
    if prompt.pending is None:
        selecting = _select(prompt, key)
        if selecting is not None:
            return selecting, None
        if key == QUIT_KEY:
            return (replace(prompt, pending=QUIT), None) if airborne else (prompt, QUIT)
        action = ACTION_KEYS.get(key.lower())
        return (replace(prompt, pending=action, typed=""), None) if action else (prompt, None)
    answered = replace(prompt, pending=None)
    if key.lower() == "y":
        if prompt.pending == QUIT:
            return answered, QUIT
        return replace(answered, message=f"sent {prompt.pending}"), prompt.pending
    return replace(answered, message=f"{prompt.pending} cancelled"), None


@dataclass
class Tracked:
    """A request sent, the vehicles it addressed when sent, and their outcomes so far."""

    request: ActionRequest
    addressed: tuple[int, ...]
    outcomes: dict[int, Outcome] = field(default_factory=dict)

    def summary(self) -> str:
        """E.g. "hold vehicle 2: done", "land all 4 vehicles: 3 done, 1 failed (vehicle 4:
        refused, ...)", "start vehicles 1, 2: 1 of 2 told"."""
        r = self.request
        whom = addressed_text(r.vehicles, len(self.addressed))
        failed = {v: o for v, o in self.outcomes.items() if not o.done}
        done = len(self.outcomes) - len(failed)
        if len(self.outcomes) < len(self.addressed):
            return f"{r.action} {whom}: {len(self.outcomes)} of {len(self.addressed)} told"
        if not failed:
            return f"{r.action} {whom}: done" if done == 1 else f"{r.action} {whom}: {done} done"
        vid, first = min(failed.items())
        why = f"(vehicle {vid}: {first.detail})"
        return f"{r.action} {whom}: {done} done, {len(failed)} failed {why}"

    def record(self) -> dict[str, Any]:
        """As JSON for the web console's page."""
        r = self.request
        return {
            "seq": r.seq, "t": r.t, "action": r.action, "vehicles": list(r.vehicles),
            "origin": r.origin, "addressed": list(self.addressed), "summary": self.summary(),
            "outcomes": {
                str(v): {"done": o.done, "detail": o.detail} for v, o in self.outcomes.items()
            },
        }  # fmt: skip


class ActionLog:
    """The latest KEPT_REQUESTS requests one publisher sent, with the outcomes their
    agents told (`on_status`: every status event of the mission, as it arrives; only
    answers that arrive after a request was sent count for it)."""

    def __init__(self, kept: int = KEPT_REQUESTS) -> None:
        self.requests: deque[Tracked] = deque(maxlen=kept)

    def sent(self, request: ActionRequest, addressed: Iterable[int]) -> Tracked:
        tracked = Tracked(request, tuple(sorted(set(addressed))))
        self.requests.append(tracked)
        return tracked

    def on_status(self, _key: str, event: StatusEvent) -> None:
        for tracked in self.requests:
            said = outcome(tracked.request, event)
            if said is not None and event.id in tracked.addressed:
                tracked.outcomes[event.id] = said

    def latest(self) -> Tracked | None:
        return self.requests[-1] if self.requests else None
