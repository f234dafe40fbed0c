"""Key expressions of the swarm bus; every topic name is built here.

swarm/<mission>/vehicle/<id>/state         VehicleState
swarm/<mission>/vehicle/<id>/observation   Observation
swarm/<mission>/vehicle/<id>/status        StatusEvent
swarm/<mission>/action                     ActionRequest (operator actions; the request
                                           lists the vehicles it is for, empty = all)
swarm/<mission>/formation/command          FormationCommand
swarm/<mission>/target/estimate            TargetEstimate
swarm/<mission>/presence/vehicle/<id>      liveliness token of an agent
swarm/<mission>/presence/gcs               liveliness token of the ground station
"""

from __future__ import annotations

import re

ROOT = "swarm"
VEHICLE_TOPICS = ("state", "observation", "status")
_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


def check_mission(mission: str) -> str:
    """A mission name usable in key expressions: 1-64 of A-Z a-z 0-9 _ -."""
    if not _NAME.fullmatch(mission):
        raise ValueError(f"mission: {mission!r} is not a valid bus name (A-Z a-z 0-9 _ -, 1-64)")
    return mission


def vehicle(mission: str, vehicle_id: int | str, topic: str) -> str:
    """Key of one vehicle's topic; vehicle_id "*" matches every vehicle."""
    if topic not in VEHICLE_TOPICS:
        raise ValueError(f"topic: one of {', '.join(VEHICLE_TOPICS)}, got {topic!r}")
    return f"{ROOT}/{check_mission(mission)}/vehicle/{vehicle_id}/{topic}"


def formation_command(mission: str) -> str:
    return f"{ROOT}/{check_mission(mission)}/formation/command"


def action(mission: str) -> str:
    return f"{ROOT}/{check_mission(mission)}/action"


def target_estimate(mission: str) -> str:
    return f"{ROOT}/{check_mission(mission)}/target/estimate"


def vehicle_presence(mission: str, vehicle_id: int | str) -> str:
    """Liveliness key of an agent; vehicle_id "*" matches every agent."""
    return f"{ROOT}/{check_mission(mission)}/presence/vehicle/{vehicle_id}"


def gcs_presence(mission: str) -> str:
    return f"{ROOT}/{check_mission(mission)}/presence/gcs"


def vehicle_id_of(key: str) -> int | None:
    """The vehicle id in a vehicle or presence key, None if there is none."""
    match = re.search(r"/vehicle/(\d+)(?:/|$)", key)
    return int(match.group(1)) if match else None
