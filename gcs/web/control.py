"""Commands from the web console's page: the operator's actions for the vehicles picked on
the page, sent by the ground station itself (its bus identity, the one that may put
operator actions) and followed to each addressed agent's outcome.

The page may command only when the console was started so (`--web-control`), and then only
a client that shows the console's key: a random secret made at start-up or handed down by
`swarm up` (`gcs.web.address.console_key`), given to the operator in the page's address
after `#key=` (a fragment: browsers send it to no server and no Referer carries it). A
command is a POST of JSON with that key in the X-Swarm-Key header and an Origin header
naming the console itself, so a page of another site in the same browser can neither send
one (it cannot set the header without a CORS preflight, which is never granted) nor read
the key.
"""

from __future__ import annotations

import hmac
from typing import Any, Final

from gcs.live_view import known_ids
from gcs.operator_actions import ActionLog, ActionPublisher, addressed_ids
from gcs.station import GroundStation
from vehicle_link.bus import keys
from vehicle_link.bus.schema import ACTIONS, MAX_ID, StatusEvent

#: Who the requests are from, in the agents' answers and the logs.
ORIGIN: Final = "web console"

Json = dict[str, Any]


def parse_command(body: Any) -> tuple[str, tuple[int, ...]]:
    """(action, vehicle ids; empty: every vehicle) of a command's JSON body
    {"action": A, "vehicles": [ids], "confirmed": true}. ValueError naming the field: an
    unknown action, ids that are not integers 1..MAX_ID, or a command not confirmed (the
    page asks the operator first; a client that did not must say so)."""
    if not isinstance(body, dict):
        raise ValueError("body: a JSON object {action, vehicles, confirmed}")
    unknown = set(body) - {"action", "vehicles", "confirmed"}
    if unknown:
        raise ValueError(f"{sorted(unknown)[0]}: unknown field")
    action = body.get("action")
    if action not in ACTIONS:
        raise ValueError(f"action: one of {', '.join(ACTIONS)}, got {action!r}")
    vehicles = body.get("vehicles", [])
    if not isinstance(vehicles, list) or not all(
        type(v) is int and 1 <= v <= MAX_ID for v in vehicles
    ):
        raise ValueError(f"vehicles: a list of vehicle ids 1..{MAX_ID}")
    if body.get("confirmed") is not True:
        raise ValueError("confirmed: must be true (the operator confirmed the command)")
    return action, tuple(sorted(set(vehicles)))


class ActionDesk:
    """The page's commands for one ground station: checks a client's key (`allows`), sends
    its commands (`command`) and keeps their outcomes (`records`, for the frames)."""

    def __init__(self, station: GroundStation, key: str) -> None:
        self.station, self._key = station, key.encode()
        mission = station.config.scenario.name
        self.publisher = ActionPublisher(station.bus, mission, ORIGIN)
        self.log = ActionLog()
        station.bus.subscribe(keys.vehicle(mission, "*", "status"), StatusEvent, self.log.on_status)

    def allows(self, key: str | None) -> bool:
        """Whether a client's key is the console's (compared in constant time)."""
        return key is not None and hmac.compare_digest(key.encode(), self._key)

    def command(self, body: Any) -> Json:
        """Send the command of a JSON body (`parse_command`; ValueError as it says): the
        request sent and the vehicles it addresses."""
        action, vehicles = parse_command(body)
        request = self.publisher.send(action, vehicles)
        snap = self.station.snapshot()
        n = self.station.config.scenario.n_vehicles
        tracked = self.log.sent(request, addressed_ids(vehicles, known_ids(snap), n))
        return tracked.record()

    def records(self) -> list[Json]:
        """The latest requests with their outcomes so far, newest last."""
        return [tracked.record() for tracked in self.log.requests]
