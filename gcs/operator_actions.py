"""Operator actions (arm-takeoff, start, hold, land, rtl) for all or some vehicles: the
ActionRequest publisher, the confirmation question, how an agent's status event answers a
request, and the live view's key bindings with their y/n confirmation.

Every action changes how aircraft move, so every one is confirmed (or `--yes` in scripts).
An agent answers a request with a StatusEvent whose detail starts with the action's name
(e.g. "land: MAV_RESULT 0").
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

from vehicle_link.bus import keys
from vehicle_link.bus.schema import ActionRequest, StatusEvent, bus_clock
from vehicle_link.bus.zenoh_io import Bus

log = logging.getLogger(__name__)

#: Live-view keys of the actions (for every vehicle of the mission).
ACTION_KEYS: Final = {"t": "arm-takeoff", "s": "start", "h": "hold", "l": "land", "r": "rtl"}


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


def on_key(prompt: KeyPrompt, key: str) -> tuple[KeyPrompt, str | None]:
    """The prompt after a key press, and the action to send now (confirmed with y), if any.
    An action key asks for confirmation; y confirms, any other key cancels."""
    if prompt.pending is None:
        action = ACTION_KEYS.get(key.lower())
        return (KeyPrompt(pending=action), None) if action else (prompt, None)
    if key.lower() == "y":
        return KeyPrompt(message=f"sent {prompt.pending}"), prompt.pending
    return KeyPrompt(message=f"{prompt.pending} cancelled"), None
