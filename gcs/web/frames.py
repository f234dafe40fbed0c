"""What the web console's page draws, as JSON-ready records: `layout(scenario)` once (the
mission's fixed geometry), `frame(snapshot, origin, truth)` at every update (the station's
`StationSnapshot`, the same record the terminal view draws, with its numbers computed by
the view's own functions, so that the two never disagree).

Mission frame ENU (m, m/s), bus-clock times (UTC s); lat/lon in degrees (WGS-84), alt m
AMSL. Positions are rounded to ROUND digits (1 mm, 1 mm/s); times are kept whole, so that
a vehicle's (id, t) names the very state the bus carried.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gcs.keeping_up import RATE_FLOOR
from gcs.live_view import DROPS_SHOWN, EVENTS_SHOWN, LINK_STALE, known_ids, orbit_error
from gcs.metrics import sphere_error
from gcs.station import StationSnapshot
from gcs.web.truth import TruthFrame
from vehicle_link.frames import enu_to_geodetic
from vehicle_link.laws.avoidance import band_half_height, obstacle_ellipse
from vehicle_link.mission.schema import Origin, Scenario

ROUND = 3
#: Degrees of lat/lon kept (1e-7 deg: about 1 cm).
ROUND_DEG = 7

Json = dict[str, Any]


def _r(values: Any, digits: int = ROUND) -> list[float]:
    return [round(float(v), digits) for v in values]


def _finite(value: float, digits: int = ROUND) -> float | None:
    return round(value, digits) if math.isfinite(value) else None


def metres_per_degree(origin: Origin) -> tuple[float, float]:
    """(north, east) metres per degree of latitude and of longitude at the origin: the
    tangent plane the page uses for the cursor's lat/lon (from the same WGS-84 conversion
    as the vehicles', over 1 m; under 0.2 m off within 1 km of the origin)."""
    lat, lon, _ = enu_to_geodetic(np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]]), origin)
    return 1.0 / float(lat[1] - lat[0]), 1.0 / float(lon[1] - lon[0])


def layout(scenario: Scenario, update_hz: float, control: bool = False) -> Json:
    """The mission's fixed geometry: origin, r_d and r_a, the geofence (circle and polygon,
    either may be null), the altitude band [floor, ceiling], the obstacles (box centre and
    half-extents; avoidance ellipse semi-axes √2 l + margin; vertical band z_o ± (l3 +
    margin)), the start positions and the targets' start; view_only: the page cannot
    command (not `control`, gcs.web.control); update_hz: the frames' rate."""
    s = scenario
    env, obstacles, margin = s.envelope, s.obstacle_set(), s.avoidance.margin
    ellipses = obstacle_ellipse(obstacles.half_extents, margin)
    bands = band_half_height(obstacles, margin)
    north, east = metres_per_degree(s.origin)
    return {
        "mission": s.name,
        "description": s.description,
        "origin": {"lat": s.origin.lat, "lon": s.origin.lon, "alt": s.origin.alt},
        "metres_per_degree": {"lat": north, "lon": east},
        "r_d": s.guidance.r_d,
        "r_a": s.laws.r_a,
        "n_vehicles": s.n_vehicles,
        "fence": None
        if env.fence_radius is None
        else {"centre": _r(env.fence_centre), "radius": env.fence_radius},
        "fence_polygon": None
        if env.fence_polygon is None
        else np.asarray(env.fence_polygon).tolist(),
        "altitude": [env.altitude_floor, env.altitude_ceiling],
        "terrain": s.terrain_height,
        "margin": margin,
        "obstacles": [
            {
                "centre": _r(c),
                "half_extents": _r(h),
                "ellipse": _r(ab),
                "band": [round(float(c[2] - b), ROUND), round(float(c[2] + b), ROUND)],
            }
            for c, h, ab, b in zip(
                obstacles.centres, obstacles.half_extents, ellipses, bands, strict=True
            )
        ],
        "starts": [_r(p) for p in s.start_positions()],
        "targets_start": [_r(t.position) for t in s.targets],
        "centre_start": _r(s.formation.centre_start),
        "view_only": not control,
        "update_hz": update_hz,
    }


def _per_vehicle(snap: StationSnapshot, origin: Origin) -> dict[int, list[float]]:
    """Each vehicle's [lat, lon, alt, formation error], by id (one vectorised pass)."""
    if not snap.states:
        return {}
    p = np.array([s.p for s in snap.states], dtype=float)
    lat, lon, alt = enu_to_geodetic(p, origin)
    rows = np.column_stack([lat, lon, alt, sphere_error(p, np.asarray(snap.centre), snap.r_a)])
    return {s.id: row for s, row in zip(snap.states, rows.tolist(), strict=True)}


def _vehicles(snap: StationSnapshot, origin: Origin) -> list[Json]:
    states = {s.id: s for s in snap.states}
    computed = _per_vehicle(snap, origin)
    out: list[Json] = []
    for vid in known_ids(snap):
        row: Json = {"id": vid, "role": snap.role(vid)}
        state = states.get(vid)
        if state is not None:
            lat, lon, alt, error = computed[vid]
            age = snap.t - state.t
            row.update(
                t=state.t,
                p=_r(state.p),
                v=_r(state.v),
                lat=round(lat, ROUND_DEG),
                lon=round(lon, ROUND_DEG),
                alt=round(alt, 2),
                autopilot=state.autopilot,
                mode=state.mode,
                armed=state.armed,
                status=state.status,
                battery=state.battery,
                link_age=round(age, ROUND),
                stale=age > LINK_STALE,
                formation_error=round(error, ROUND) if vid in snap.members else None,
            )
        out.append(row)
    return out


def _estimate(snap: StationSnapshot) -> Json | None:
    est = snap.estimate
    if est is None or not math.isfinite(float(est.state[0])):
        return {"status": est.status.value} if est is not None else None
    major, minor, angle = est.position_ellipse()
    return {
        "status": est.status.value,
        "usable": est.usable,
        "p": _r(est.position),
        "v": _r(est.velocity),
        "speed": round(est.speed, ROUND),
        "ellipse": [_finite(major), _finite(minor), _finite(angle, 5)],
        "age": _finite(est.age),
    }


def frame(snap: StationSnapshot, origin: Origin, truth: TruthFrame | None = None) -> Json:
    """One update of the page: the vehicles (role, state, lat/lon, link age and whether it
    is stale, formation error for members), the formation (centre, r_a, r_d, members,
    leader, guidance, search radius), the target estimate (1-σ ellipse: semi-axes m and
    the major axis's angle, rad counter-clockwise from east), the truth (None unless the
    emulator's log is read), and the terminal view's numbers: orbit error, command rate
    (and whether it is under RATE_FLOOR of the configured rate), late agent steps, bus
    drops (total and the largest DROPS_SHOWN), the latest EVENTS_SHOWN status events and
    the active alarms (`gcs.alarms`)."""
    drops = sorted(snap.drops, key=lambda d: -d[1])
    error = orbit_error(snap)
    return {
        "t": snap.t,
        "mission": snap.mission,
        "vehicles": _vehicles(snap, origin),
        "centre": _r(snap.centre),
        "r_a": snap.r_a,
        "r_d": snap.r_d,
        "members": list(snap.members),
        "leader": snap.leader,
        "guidance": snap.guidance,
        "search_radius": None if snap.search_radius is None else round(snap.search_radius, 2),
        "estimate": _estimate(snap),
        "truth": None if truth is None else truth.as_json(),
        "orbit_error": None if error is None else round(error, ROUND),
        "commands_sent": snap.commands_sent,
        "command_rate": round(snap.command_rate, 2),
        "rate": snap.rate,
        "behind": snap.command_rate < RATE_FLOOR * snap.rate,
        "rate_floor": RATE_FLOOR,
        "late_steps": sum(state.missed for state in snap.states),
        "drops_total": sum(n for _, n in snap.drops),
        "drops": [[key, reason, n] for (key, reason), n in drops[:DROPS_SHOWN]],
        "events": [
            {"t": e.t, "id": e.id, "status": e.status, "detail": e.detail}
            for e in snap.events[-EVENTS_SHOWN:]
        ],
        "alarms": [{"key": a.key, "text": a.text} for a in snap.alarms],
    }
