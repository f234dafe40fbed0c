"""Preflight validation of a scenario (`swarm check MISSION`): the mission as a whole.

The loader has already checked every key on its own (types, ranges, unknown keys); here the
values are checked against each other, without flying: does the geofence hold the starts and
the planned orbit, does the altitude band hold the sphere, do obstacles swallow the orbit or
the starts, are the gains stable at the law rate and the speeds within the limits, can a
camera see the target. Each check is a pure function of the scenario returning `Finding`s;
`check` runs them all.

Levels: an *error* means the mission must not fly as written (it leaves the envelope, starts
inside an obstacle, cannot converge or cannot keep up); a *warning* means it flies, degraded
or with little margin, and says how. Every finding names the key to change (dotted, as the
loader names them: `guidance.r_d`, `vehicles[2].position`, `obstacles[0]`) and gives the
numbers behind it, also in `Finding.values` for machines.

Geometry (SPEC §2, §3): the formation centre orbits the target at r_d and the drones sit on
the sphere r_a around it, so every drone of a settled formation is within r_d + r_a of the
target horizontally and within guidance.altitude ± r_a vertically. The target's planned
track is sampled over the scenario's duration (a waypoint path over the whole path); a
manoeuvring target's track is one draw of its random model, so findings along it are
warnings. Before the first estimate (and without a `[tracking] cue`) the ground station
holds the centre where it starts (`formation.centre_start`, or the leader's start), and the
formation forms around it there.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vehicle_link.laws import thomson
from vehicle_link.laws.avoidance import (
    band_half_height,
    box_signed_distance,
    ellipse_radius,
    in_band,
    obstacle_ellipse,
    obstacle_radius,
)
from vehicle_link.laws.camera import CameraConfig, footprint, visible
from vehicle_link.laws.envelope import Envelope
from vehicle_link.laws.formation import LOOP_DELAY_LIMIT
from vehicle_link.laws.thomson import fibonacci_sphere
from vehicle_link.mission.schema import Scenario, TargetConfig

Array = NDArray[np.float64]

ERROR = "error"
WARNING = "warning"
LEVELS = (ERROR, WARNING)

#: Clearance (m) wanted between the sphere (guidance.altitude ± r_a) and the altitude band's
#: floor and ceiling; less is a warning, and so is a band that cuts the sphere if the drones'
#: arrangement still fits it turned (`arrangement_fits`); an error if it does not.
ALTITUDE_MARGIN = 1.0
#: Sampled sphere loop, radial stiffness K = 2·k_s·r_a² (1/s) times the law period T (s).
#: Measured with `swarm sim paper-1` (K = 40 1/s, vehicle time constant 0.3 s): K·T ≤ 1.0
#: settles as at 50 Hz (7.6–8.0 s); 1.33 in 10.5 s, 1.48 in 13.6 s, 1.6 (25 Hz) rings and
#: settles in 17 s; 1.82 never settles (0.25 m sphere error), 2.0 (20 Hz) and above keep a
#: limit cycle that only the saturation bounds.
LOOP_KT_ERROR = 1.6
LOOP_KT_WARNING = 1.25
#: The camera the checks assume: the emulator's default. Real cameras differ: camera findings
#: are warnings.
CAMERA = CameraConfig()
#: Sampling of the target's track: at most this step (s) and this many samples (fewer for
#: a manoeuvring target, whose every sample replays its random accelerations from t = 0).
TRACK_STEP = 0.25
TRACK_SAMPLES = 4000
TRACK_SAMPLES_MANOEUVRE = 500
#: Points on an ellipse's boundary, on a sphere, on an orbit circle (sampled geometry).
_ELLIPSE_POINTS = 2048
_SPHERE_POINTS = 256
_ORBIT_POINTS = 72
_ORIENTATIONS = 20000
#: Every direction is within this angle (rad) of one of the _ORIENTATIONS sampled (measured
#: 0.018), so a sampled turn of an arrangement puts each drone within this much (r_a) in z
#: of where the best turn would.
_ORIENTATION_GAP = 0.02


@dataclass(frozen=True)
class Finding:
    """One problem: level (ERROR or WARNING), the dotted key to change, a one-line message
    with its numbers, the check that found it, and those numbers by name."""

    level: str
    key: str
    message: str
    check: str = ""
    values: dict[str, float] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ValueError(f"level: must be one of {', '.join(LEVELS)}, got {self.level!r}")

    def line(self) -> str:
        """`LEVEL KEY: message (numbers)`."""
        return f"{self.level.upper()} {self.key}: {self.message}"

    def as_dict(self) -> dict[str, object]:
        return {
            "level": self.level,
            "key": self.key,
            "message": self.message,
            "check": self.check,
            "values": dict(self.values),
        }


def _num(x: float) -> str:
    """A number for a message: 4 significant digits, no exponent from 1e-4 up."""
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    if abs(x) >= 1e4:
        return f"{x:.0f}"
    text = f"{x:.4g}"
    return "0" if text == "-0" else text


def _xy(p: Array) -> str:
    return f"({_num(p[0])}, {_num(p[1])})"


def errors(findings: list[Finding]) -> list[Finding]:
    return [f for f in findings if f.level == ERROR]


def warnings(findings: list[Finding]) -> list[Finding]:
    return [f for f in findings if f.level == WARNING]


def summary_line(name: str, findings: list[Finding]) -> str:
    """`NAME: E errors, W warnings: ok to fly | must not fly`."""
    n_err, n_warn = len(errors(findings)), len(warnings(findings))
    verdict = "must not fly" if n_err else "ok to fly"
    return (
        f"{name}: {n_err} error{'s' * (n_err != 1)}, "
        f"{n_warn} warning{'s' * (n_warn != 1)}: {verdict}"
    )


# --- geometry helpers ------------------------------------------------------------------------


@dataclass(frozen=True)
class Track:
    """A target's planned track: times t (K,) s, positions p (K, 2) m, velocities v (K, 2)."""

    t: Array
    p: Array
    v: Array


@functools.lru_cache(maxsize=64)
def target_track(target: TargetConfig, duration: float, terrain: float = 0.0) -> Track:
    """The target's track sampled over the duration (a waypoint path: over the whole path
    or the duration, whichever is longer, every vertex included). Cached: do not modify."""
    horizon = float(duration)
    extra: list[float] = []
    if target.waypoints:
        closing = [target.position] if target.loop else []
        pts = np.array([target.position, *target.waypoints, *closing], dtype=float)
        lengths = np.hypot(*np.diff(pts, axis=0).T)
        ends = np.cumsum(lengths) / target.speed
        extra = [float(e) for e in ends]
        horizon = max(horizon, float(ends[-1]) if len(ends) else 0.0)
    samples = TRACK_SAMPLES_MANOEUVRE if target.manoeuvre > 0 else TRACK_SAMPLES
    step = max(TRACK_STEP, horizon / samples)
    times = np.unique(np.concatenate([np.arange(0.0, horizon, step), [horizon], extra]))
    states = [target.state_at(float(t), terrain) for t in times]
    return Track(
        t=times,
        p=np.array([s[0][:2] for s in states]),
        v=np.array([s[1][:2] for s in states]),
    )


def _segment_distance(q: Array, a: Array, b: Array) -> Array:
    """Distances from points q (K, 2) to the segments a[m]–b[m] (M, 2): (K, M)."""
    ab = b - a
    t = np.einsum("kmj,mj->km", q[:, None, :] - a[None], ab) / np.einsum("mj,mj->m", ab, ab)
    closest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.asarray(np.linalg.norm(q[:, None, :] - closest, axis=-1), dtype=float)


def fence_room(env: Envelope, xy: Array) -> Array:
    """Signed horizontal room (m) of points xy (K, 2) inside every geofence: the distance to
    the nearest fence boundary inside, minus the distance outside; +inf without a fence."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    room = np.full(xy.shape[0], np.inf)
    if env.fence_radius is not None:
        room = np.minimum(room, env.fence_radius - np.hypot(*(xy - env.fence_centre).T))
    if env.fence_polygon is not None:
        v = np.asarray(env.fence_polygon, dtype=float)
        edges = env._edges
        assert edges is not None
        normals, offsets = edges
        inside = offsets[None, :] - xy @ normals.T  # (K, M), all >= 0 inside
        poly = inside.min(axis=1)
        outside = poly < 0
        if outside.any():
            poly[outside] = -_segment_distance(xy[outside], v, np.roll(v, -1, axis=0)).min(axis=1)
        room = np.minimum(room, poly)
    return room


def fence_text(env: Envelope) -> str:
    parts = []
    if env.fence_radius is not None:
        parts.append(
            f"envelope.fence_radius {_num(env.fence_radius)} m around "
            f"{_xy(np.array(env.fence_centre))}"
        )
    if env.fence_polygon is not None:
        parts.append(f"envelope.fence_polygon of {len(env.fence_polygon)} vertices")
    return " and ".join(parts)


def _ellipse_distances(P: Array, ab: Array) -> tuple[Array, Array]:
    """Nearest and farthest horizontal distance (m) from points P (K, 2) (relative to the
    ellipse centre) to the filled ellipse with semi-axes ab (2,); nearest is 0 inside."""
    t = np.linspace(0.0, 2.0 * np.pi, _ELLIPSE_POINTS, endpoint=False)
    boundary = np.column_stack([ab[0] * np.cos(t), ab[1] * np.sin(t)])
    near, far = np.empty(P.shape[0]), np.empty(P.shape[0])
    for lo in range(0, P.shape[0], 256):  # in blocks: a long track would need 100s of MB
        d = np.linalg.norm(P[lo : lo + 256, None, :] - boundary[None], axis=-1)
        near[lo : lo + 256], far[lo : lo + 256] = d.min(axis=1), d.max(axis=1)
    near[ellipse_radius(P, ab) <= 1.0] = 0.0
    return near, far


#: The Thomson arrangement of n unit charges and its smallest gap
#: (`vehicle_link.laws.thomson`), importable from here too.
thomson_points = thomson.thomson_points
thomson_spacing = thomson.thomson_spacing


def arrangement_fits(n: int, below: float, above: float) -> bool:
    """True when some orientation of n drones' Thomson arrangement on the unit sphere puts
    every drone between -below and +above in z (the altitude band around the centre, in
    units of r_a). The laws fix the radius and the spacing but not the orientation, so a
    formation pressed by the band turns until it fits, if it can (a tetrahedron fits
    under a ceiling at +r_a/3). The turns are sampled: fits to within _ORIENTATION_GAP."""
    if below >= 1.0 and above >= 1.0:
        return True
    z = thomson_points(n) @ fibonacci_sphere(_ORIENTATIONS).T  # (n, orientations)
    gap = _ORIENTATION_GAP
    room = (z.max(axis=0) <= above + gap) & (z.min(axis=0) >= -below - gap)
    return bool(np.any(room))


def _waiting_centre(s: Scenario) -> tuple[Array, str]:
    """Where the formation forms at the start, and the key that sets it."""
    if s.formation.mode == "leader":
        i = s.formation.leader
        return np.array(s.vehicles[i].position, dtype=float), f"vehicles[{i}].position"
    return np.array(s.formation.centre_start, dtype=float), "formation.centre_start"


def _track_key(j: int, target: TargetConfig) -> tuple[str, str]:
    """The key of target j's motion, and the level of a finding along its track."""
    if target.waypoints:
        return f"targets[{j}].waypoints", ERROR
    if target.manoeuvre > 0:
        return f"targets[{j}].manoeuvre", WARNING
    return f"targets[{j}].velocity", ERROR


def _moves(track: Track) -> bool:
    return bool(np.ptp(track.p, axis=0).max() > 0) if track.p.shape[0] > 1 else False


def _tracks(s: Scenario) -> list[Track]:
    return [target_track(t, s.duration, s.terrain_height) for t in s.targets]


# --- the checks ------------------------------------------------------------------------------


def check_geofence(s: Scenario) -> list[Finding]:
    """The geofence holds every start, the formation around its start, and the orbit
    (r_d + r_a around the target) along the target's track; a search spiral fits too."""
    name = "geofence"
    env = s.envelope
    if env.fence_radius is None and env.fence_polygon is None:
        return [
            Finding(
                WARNING,
                "envelope.fence_radius",
                "no geofence (neither envelope.fence_radius nor envelope.fence_polygon): "
                "nothing bounds where the formation flies",
                name,
            )
        ]
    out: list[Finding] = []
    fence = fence_text(env)
    starts = s.start_positions()
    room = fence_room(env, starts[:, :2])
    for i in np.flatnonzero(room < 0):
        out.append(
            Finding(
                ERROR,
                f"vehicles[{i}].position",
                f"starts {_num(-room[i])} m outside the geofence ({fence})",
                name,
                {"outside": float(-room[i])},
            )
        )
    r_a, r_d = s.laws.r_a, s.guidance.r_d
    centre, key = _waiting_centre(s)
    c_room = float(fence_room(env, centre[:2])[0])
    if s.formation.mode == "virtual" and c_room < 0:
        out.append(
            Finding(
                ERROR,
                key,
                f"the virtual centre starts {_num(-c_room)} m outside the geofence ({fence})",
                name,
                {"outside": -c_room},
            )
        )
    elif 0 <= c_room < r_a:
        out.append(
            Finding(
                WARNING,
                key,
                f"the formation forms around its centre's start {_xy(centre)}, "
                f"{_num(c_room)} m inside the geofence, less than r_a = {_num(r_a)} m: "
                f"drones on the sphere are clipped at the fence ({fence})",
                name,
                {"room": c_room, "r_a": r_a},
            )
        )
    need = r_d + r_a
    search = s.formation.on_target_lost
    for j, (target, track) in enumerate(zip(s.targets, _tracks(s), strict=True)):
        t_room = fence_room(env, track.p)
        start = float(t_room[0])
        if start < 0:
            out.append(
                Finding(
                    ERROR,
                    f"targets[{j}].position",
                    f"the target starts {_num(-start)} m outside the geofence ({fence})",
                    name,
                    {"outside": -start},
                )
            )
        elif start < need:
            out.append(
                Finding(
                    ERROR,
                    f"targets[{j}].position",
                    f"the orbit around the target's start leaves the geofence: it needs "
                    f"r_d + r_a = {_num(need)} m inside, the target is {_num(start)} m inside "
                    f"({fence})",
                    name,
                    {"room": start, "needed": need},
                )
            )
        elif _moves(track) and t_room.min() < need:
            k = int(np.argmax(t_room < need))
            worst = float(t_room.min())
            track_key, level = _track_key(j, target)
            values = {"t": float(track.t[k]), "room": worst, "needed": need}
            text = (
                f"the orbit around the target leaves the geofence from t = {_num(track.t[k])} s "
                f"at {_xy(track.p[k])} (it needs r_d + r_a = {_num(need)} m inside)"
            )
            if worst < 0:
                out_k = int(np.argmax(t_room < 0))
                values["t_outside"] = float(track.t[out_k])
                text += (
                    f"; the target itself leaves it at t = {_num(track.t[out_k])} s, up to "
                    f"{_num(-worst)} m outside"
                )
            else:
                text += f"; the track comes within {_num(worst)} m of the fence"
            out.append(Finding(level, track_key, f"{text} ({fence})", name, values))
        if search.behaviour == "search" and start >= need:
            reach = search.max_radius + r_a
            worst = float(t_room.min())
            if worst < reach:
                out.append(
                    Finding(
                        WARNING,
                        "formation.on_target_lost.max_radius",
                        f"a search around targets[{j}]'s track can reach max_radius + r_a = "
                        f"{_num(reach)} m from it, but the track comes within {_num(worst)} m "
                        f"of the geofence: the fence clips the spiral ({fence})",
                        name,
                        {"reach": reach, "room": worst},
                    )
                )
    return out


def check_altitude_band(s: Scenario) -> list[Finding]:
    """The altitude band holds the sphere around the formation altitude with
    ALTITUDE_MARGIN to spare, every start altitude and the sphere where it forms."""
    name = "altitude"
    env = s.envelope
    h, r_a = s.guidance.altitude, s.laws.r_a
    floor, ceiling = env.altitude_floor, env.altitude_ceiling
    band = f"[{_num(floor)}, {_num(ceiling)}] m"
    out: list[Finding] = []
    if not floor < h < ceiling:
        out.append(
            Finding(
                ERROR,
                "guidance.altitude",
                f"the formation altitude {_num(h)} m is outside the altitude band {band} "
                "(envelope.altitude_floor, envelope.altitude_ceiling)",
                name,
                {"altitude": h, "floor": floor, "ceiling": ceiling},
            )
        )
    else:
        n = max(int(s.sphere_members().sum()), 1)
        fits = arrangement_fits(n, (h - floor) / r_a, (ceiling - h) / r_a)
        for key, room, side, edge in (
            ("envelope.altitude_floor", h - r_a - floor, "bottom", floor),
            ("envelope.altitude_ceiling", ceiling - (h + r_a), "top", ceiling),
        ):
            z = h - r_a if side == "bottom" else h + r_a
            side_name = "floor" if side == "bottom" else "ceiling"
            sign = "-" if side == "bottom" else "+"
            values = {"sphere_edge": z, "limit": edge, "room": room, "margin": ALTITUDE_MARGIN}
            text = (
                f"the sphere's {side}, guidance.altitude {sign} r_a = {_num(h)} {sign} "
                f"{_num(r_a)} = {_num(z)} m"
            )
            verb = "below the floor" if side == "bottom" else "above the ceiling"
            if room < 0 and not fits:
                out.append(
                    Finding(
                        ERROR,
                        key,
                        f"{text}, is {_num(-room)} m {verb} {_num(edge)} m, and no orientation "
                        f"of the {n} drones' arrangement fits the band {band}: the envelope "
                        "flattens the formation",
                        name,
                        values,
                    )
                )
            elif room < 0:
                out.append(
                    Finding(
                        WARNING,
                        key,
                        f"{text}, is {_num(-room)} m {verb} {_num(edge)} m: the {n} drones fit "
                        "only in some orientations of their arrangement, and the envelope "
                        "clips them until the formation turns to one",
                        name,
                        values,
                    )
                )
            elif room < ALTITUDE_MARGIN:
                out.append(
                    Finding(
                        WARNING,
                        key,
                        f"{text}, is only {_num(room)} m from the {side_name} "
                        f"{_num(edge)} m (margin {_num(ALTITUDE_MARGIN)} m): drones off their "
                        "slot get clipped",
                        name,
                        values,
                    )
                )
    if floor <= s.terrain_height:
        out.append(
            Finding(
                WARNING,
                "envelope.altitude_floor",
                f"the floor {_num(floor)} m is not above the terrain (terrain_height "
                f"{_num(s.terrain_height)} m): the envelope does not keep the drones off the "
                "ground",
                name,
                {"floor": floor, "terrain": s.terrain_height},
            )
        )
    for i, p in enumerate(s.start_positions()):
        if p[2] < floor or p[2] > ceiling:
            where = (
                f"below the floor {_num(floor)}"
                if p[2] < floor
                else f"above the ceiling {_num(ceiling)}"
            )
            out.append(
                Finding(
                    ERROR,
                    f"vehicles[{i}].position",
                    f"starts at z = {_num(p[2])} m, {where} m of the altitude band {band}",
                    name,
                    {"z": float(p[2]), "floor": floor, "ceiling": ceiling},
                )
            )
    centre, key = _waiting_centre(s)
    low, high = centre[2] - r_a, centre[2] + r_a
    inside_band = floor <= centre[2] <= ceiling  # a start outside the band is reported above
    # a centre starting at the formation altitude is the sphere checked above
    moved = abs(centre[2] - h) > 1e-9
    if moved and inside_band and (low < floor or high > ceiling):
        out.append(
            Finding(
                WARNING,
                key,
                f"the formation forms around its centre's start at z = {_num(centre[2])} ± "
                f"r_a {_num(r_a)} m, beyond the altitude band {band}: the envelope clips it "
                "until the centre reaches guidance.altitude",
                name,
                {"z": float(centre[2]), "r_a": r_a, "floor": floor, "ceiling": ceiling},
            )
        )
    elif moved and s.formation.mode == "virtual" and not inside_band:
        out.append(
            Finding(
                WARNING,
                key,
                f"the virtual centre starts at z = {_num(centre[2])} m, outside the altitude "
                f"band {band}: the formation forms clipped until the centre climbs to "
                "guidance.altitude",
                name,
                {"z": float(centre[2]), "floor": floor, "ceiling": ceiling},
            )
        )
    return out


def check_obstacles(s: Scenario) -> list[Finding]:
    """No obstacle's avoidance ellipse (the box grown by avoidance.margin, in its band at
    the formation altitude) swallows a target's start, crosses the orbit around it, or
    crosses the orbit along the target's track."""
    name = "obstacles"
    out: list[Finding] = []
    if not s.obstacles:
        return out
    r_a, r_d = s.laws.r_a, s.guidance.r_d
    margin = s.avoidance.margin
    tracks = _tracks(s)
    # the sphere at the formation altitude, h ± r_a, overlaps the band z_o ± half
    obstacles = s.obstacle_set()
    h, z_o = s.guidance.altitude, obstacles.centres[:, 2]
    half = band_half_height(obstacles, margin)
    in_formation_band = (h - r_a <= z_o + half) & (h + r_a >= z_o - half)
    for k, o in enumerate(s.obstacles):
        if not in_formation_band[k]:
            continue
        ab = obstacle_ellipse(np.array(o.half_extents), margin)
        centre = np.array(o.centre[:2], dtype=float)
        shape = (
            f"semi-axes {_num(ab[0])} m and {_num(ab[1])} m with avoidance.margin {_num(margin)} m"
        )
        key = f"obstacles[{k}]"
        for j, track in enumerate(tracks):
            P = track.p - centre
            near, far = _ellipse_distances(P, ab)
            R0 = float(ellipse_radius(P[0], ab))
            values = {"near": float(near[0]), "far": float(far[0]), "r_d": r_d, "r_a": r_a}
            if R0 <= 1.0:
                out.append(
                    Finding(
                        ERROR,
                        key,
                        f"its avoidance ellipse ({shape}) swallows targets[{j}]'s start "
                        f"{_xy(track.p[0])} (scaled radius {_num(R0)} ≤ 1): the formation "
                        "cannot orbit a target inside it",
                        name,
                        {**values, "scaled_radius": R0},
                    )
                )
                continue
            if near[0] <= r_d <= far[0]:
                out.append(
                    Finding(
                        ERROR,
                        key,
                        f"its avoidance ellipse ({shape}) crosses the orbit r_d = {_num(r_d)} m "
                        f"around targets[{j}]'s start (the ellipse spans {_num(near[0])} to "
                        f"{_num(far[0])} m from the target): the centre's orbit runs through it",
                        name,
                        values,
                    )
                )
                continue
            if near[0] < r_d + r_a and far[0] > r_d - r_a:
                out.append(
                    Finding(
                        WARNING,
                        key,
                        f"its avoidance ellipse ({shape}) comes within {_num(near[0])} m of "
                        f"targets[{j}]'s start, inside r_d + r_a = {_num(r_d + r_a)} m: drones on "
                        "the orbit are pushed around it",
                        name,
                        values,
                    )
                )
                continue
            hit = (near <= r_d) & (far >= r_d)
            if _moves(track) and hit.any():
                i = int(np.argmax(hit))
                out.append(
                    Finding(
                        WARNING,
                        key,
                        f"its avoidance ellipse ({shape}) crosses the orbit around targets[{j}]'s "
                        f"track from t = {_num(track.t[i])} s at {_xy(track.p[i])}: the "
                        "formation is pushed around it there",
                        name,
                        {"t": float(track.t[i]), "r_d": r_d},
                    )
                )
    return out


def check_starts(s: Scenario) -> list[Finding]:
    """No vehicle starts inside an obstacle box (error) or its avoidance ellipse (warning),
    and every pair of starts is at least envelope.min_separation apart."""
    name = "starts"
    out: list[Finding] = []
    p = s.start_positions()
    if s.obstacles:
        obstacles = s.obstacle_set()
        depth = box_signed_distance(p, obstacles)
        band = in_band(p, obstacles, s.avoidance.margin)
        radius = obstacle_radius(p, obstacles, s.avoidance.margin)
        for i in range(p.shape[0]):
            for k in range(len(obstacles)):
                if depth[i, k] <= 0:
                    out.append(
                        Finding(
                            ERROR,
                            f"vehicles[{i}].position",
                            f"starts inside obstacles[{k}] ({_num(-depth[i, k])} m from its "
                            "nearest face)",
                            name,
                            {"depth": float(-depth[i, k])},
                        )
                    )
                    continue
                R = float(radius[i, k])
                if band[i, k] and R <= 1.0:
                    out.append(
                        Finding(
                            WARNING,
                            f"vehicles[{i}].position",
                            f"starts inside the avoidance ellipse of obstacles[{k}] (scaled "
                            f"radius {_num(R)} ≤ 1): it first leaves along the normal at "
                            f"avoidance.escape_speed {_num(s.avoidance.escape_speed)} m/s or more",
                            name,
                            {"scaled_radius": R},
                        )
                    )
    min_sep = s.envelope.min_separation
    if min_sep > 0 and p.shape[0] > 1:
        d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
        for i, j in np.argwhere(np.triu(d < min_sep, k=1)).tolist():
            out.append(
                Finding(
                    ERROR,
                    f"vehicles[{j}].position",
                    f"starts {_num(d[i, j])} m from vehicles[{i}], closer than "
                    f"envelope.min_separation {_num(min_sep)} m",
                    name,
                    {"distance": float(d[i, j]), "min_separation": min_sep},
                )
            )
    return out


def check_speeds(s: Scenario) -> list[Finding]:
    """The centre's speed (field speed k_a·v0 plus the target's) within guidance.max_speed;
    the centre's top speed below the drones' limits with room for the sphere correction
    (laws.saturation); the orbit's centripetal acceleration within the limits; the centre's
    climb below the vertical limit; a search spiral slower than the field."""
    name = "speeds"
    out: list[Finding] = []
    g, env, model = s.guidance, s.envelope, s.vehicle
    field_speed = g.k_a * g.v0
    speeds = [float(np.hypot(*tr.v.T).max()) for tr in _tracks(s)]
    j = int(np.argmax(np.array(speeds)))
    v_t = speeds[j]
    # a manoeuvring target's speed is one draw of its random model: warn, do not refuse
    drawn = s.targets[j].manoeuvre > 0
    hard = WARNING if drawn else ERROR
    moves = "moves (in its seeded random manoeuvres)" if drawn else "moves"
    need = field_speed + v_t
    values = {"field_speed": field_speed, "target_speed": v_t, "max_speed": g.max_speed}
    if v_t >= g.max_speed:
        out.append(
            Finding(
                hard,
                "guidance.max_speed",
                f"targets[{j}] {moves} at up to {_num(v_t)} m/s, not below guidance.max_speed "
                f"{_num(g.max_speed)} m/s: the centre cannot catch it",
                name,
                values,
            )
        )
    elif need > g.max_speed:
        out.append(
            Finding(
                WARNING,
                "guidance.max_speed",
                f"the field speed k_a·v0 = {_num(field_speed)} m/s plus the target's "
                f"{_num(v_t)} m/s = {_num(need)} m/s exceeds guidance.max_speed "
                f"{_num(g.max_speed)} m/s: the centre command saturates and the orbit is "
                "distorted",
                name,
                values,
            )
        )
    top = min(g.max_speed, need)
    for key, limit in (
        ("envelope.max_speed_h", env.max_speed_h),
        ("vehicle.max_speed_h", model.max_speed_h),
    ):
        if min(v_t, g.max_speed) >= limit:
            out.append(
                Finding(
                    hard,
                    key,
                    f"targets[{j}] {moves} at up to {_num(v_t)} m/s, not below {key} "
                    f"{_num(limit)} m/s: the drones cannot follow it",
                    name,
                    {"target_speed": v_t, "limit": limit},
                )
            )
        elif top >= limit:
            out.append(
                Finding(
                    WARNING,
                    key,
                    f"the centre flies at up to {_num(top)} m/s (k_a·v0 + target speed, within "
                    f"guidance.max_speed), not below {key} {_num(limit)} m/s: the drones lag "
                    "it where it flies fastest",
                    name,
                    {"centre_speed": top, "limit": limit},
                )
            )
    if top < env.max_speed_h < top + s.laws.saturation:
        out.append(
            Finding(
                WARNING,
                "laws.saturation",
                f"the centre's top speed {_num(top)} m/s plus laws.saturation "
                f"{_num(s.laws.saturation)} m/s = {_num(top + s.laws.saturation)} m/s exceeds "
                f"envelope.max_speed_h {_num(env.max_speed_h)} m/s: at speed the envelope "
                "clips the sphere correction",
                name,
                {"centre_speed": top, "saturation": s.laws.saturation, "limit": env.max_speed_h},
            )
        )
    if env.max_speed_h > model.max_speed_h:
        out.append(
            Finding(
                WARNING,
                "envelope.max_speed_h",
                f"{_num(env.max_speed_h)} m/s is above vehicle.max_speed_h "
                f"{_num(model.max_speed_h)} m/s: the envelope allows more than the vehicle "
                "model flies",
                name,
                {"envelope": env.max_speed_h, "vehicle": model.max_speed_h},
            )
        )
    if g.max_climb >= env.max_speed_v:
        out.append(
            Finding(
                WARNING,
                "guidance.max_climb",
                f"the centre climbs at up to {_num(g.max_climb)} m/s, not below "
                f"envelope.max_speed_v {_num(env.max_speed_v)} m/s: the drones lag it while "
                "it climbs",
                name,
                {"max_climb": g.max_climb, "limit": env.max_speed_v},
            )
        )
    accel = field_speed**2 / g.r_d
    accel_values = {"accel": accel, "field_speed": field_speed, "r_d": g.r_d}
    if accel > model.max_accel_h:
        out.append(
            Finding(
                ERROR,
                "guidance.r_d",
                f"the orbit's centripetal acceleration (k_a·v0)²/r_d = {_num(field_speed)}²/"
                f"{_num(g.r_d)} = {_num(accel)} m/s² exceeds vehicle.max_accel_h "
                f"{_num(model.max_accel_h)} m/s²: the drones cannot follow the centre round "
                "the orbit",
                name,
                {**accel_values, "limit": model.max_accel_h},
            )
        )
    elif accel > env.max_accel:
        out.append(
            Finding(
                WARNING,
                "guidance.r_d",
                f"the orbit's centripetal acceleration (k_a·v0)²/r_d = {_num(accel)} m/s² "
                f"exceeds envelope.max_accel {_num(env.max_accel)} m/s²: the acceleration "
                "feed-forward is clipped and the drones lag the turning centre",
                name,
                {**accel_values, "limit": env.max_accel},
            )
        )
    search = s.formation.on_target_lost
    if search.behaviour == "search":
        growth_values = {"growth": search.growth, "field_speed": field_speed}
        if search.growth >= field_speed:
            out.append(
                Finding(
                    ERROR,
                    "formation.on_target_lost.growth",
                    f"the search circle grows at {_num(search.growth)} m/s, not below the field "
                    f"speed k_a·v0 = {_num(field_speed)} m/s: the centre cannot follow the spiral",
                    name,
                    growth_values,
                )
            )
        elif search.growth > 0.5 * field_speed:
            out.append(
                Finding(
                    WARNING,
                    "formation.on_target_lost.growth",
                    f"the search circle grows at {_num(search.growth)} m/s, more than half the "
                    f"field speed k_a·v0 = {_num(field_speed)} m/s: the centre lags the spiral",
                    name,
                    growth_values,
                )
            )
    return out


def check_loop_rate(s: Scenario) -> list[Finding]:
    """The sampled sphere loop: radial stiffness K = 2·k_s·r_a² times the law period
    T = 1/formation.setpoint_rate well below 2 (LOOP_KT_ERROR, LOOP_KT_WARNING)."""
    name = "loop-rate"
    K = s.laws.radial_stiffness
    rate = s.formation.setpoint_rate
    kt = K / rate
    values = {"K": K, "T": 1.0 / rate, "KT": kt, "setpoint_rate": rate}
    text = (
        f"the sphere loop's K·T = 2·k_s·r_a² / setpoint_rate = {_num(K)} 1/s · "
        f"{_num(1.0 / rate)} s = {_num(kt)}"
    )
    if kt > LOOP_KT_ERROR:
        return [
            Finding(
                ERROR,
                "formation.setpoint_rate",
                f"{text} > {_num(LOOP_KT_ERROR)}: the sampled loop rings or diverges (K = 40 "
                f"1/s needs ≥ 25 Hz); this K needs ≥ {_num(K / LOOP_KT_ERROR)} Hz, "
                f"{_num(K / LOOP_KT_WARNING)} Hz to settle well",
                name,
                values,
            )
        ]
    if kt > LOOP_KT_WARNING:
        return [
            Finding(
                WARNING,
                "formation.setpoint_rate",
                f"{text} > {_num(LOOP_KT_WARNING)}: little damping, the formation settles "
                f"slowly; ≥ {_num(K / LOOP_KT_WARNING)} Hz settles well",
                name,
                values,
            )
        ]
    return []


def check_vehicle_response(s: Scenario) -> list[Finding]:
    """A mission that states its vehicle's response delay d flies gains fitted to it
    (`Scenario.flown_gains`: K·(T + 2 d) ≤ LOOP_DELAY_LIMIT): say so where they differ from
    `[laws]`, with the factor, since the formation then reaches its sphere that much more
    slowly."""
    d = s.vehicle.response_delay
    flown = s.flown_gains()
    if d is None or flown.radial_scale == s.laws.radial_scale:
        return []
    alpha = flown.radial_scale / s.laws.radial_scale
    K = s.laws.radial_stiffness
    T = 1.0 / s.formation.setpoint_rate
    values = {"K": K, "T": T, "d": d, "KTd": K * (T + 2.0 * d), "scale": alpha}
    return [
        Finding(
            WARNING,
            "vehicle.response_delay",
            f"the sphere loop's K·(T + 2d) = {_num(K)} 1/s · ({_num(T)} + 2·{_num(d)}) s = "
            f"{_num(values['KTd'])} > {_num(LOOP_DELAY_LIMIT)} for a vehicle that answers "
            f"{_num(d)} s late: the radial part of F_s + F_r is flown scaled by "
            f"{_num(alpha)} (radial stiffness {_num(K * alpha)} 1/s; the same formation, "
            f"reaching its sphere {_num(1 / alpha)} times more slowly)",
            "vehicle-response",
            values,
        )
    ]


def check_spacing(s: Scenario) -> list[Finding]:
    """The sphere has room for its members at envelope.min_separation: the Thomson spacing
    of N members on the sphere r_a (and, with a leader at the centre, r_a itself) against
    the separation; less than twice it is a warning."""
    name = "spacing"
    min_sep = s.envelope.min_separation
    n = int(s.sphere_members().sum())
    r_a = s.laws.r_a
    if min_sep <= 0:
        if s.n_vehicles > 1:
            return [
                Finding(
                    WARNING,
                    "envelope.min_separation",
                    "is 0: only the repulsion law keeps the drones apart, the envelope does not",
                    name,
                )
            ]
        return []
    out: list[Finding] = []
    if n >= 2:
        unit = thomson_spacing(n)
        gap = unit * r_a
        values = {"n": float(n), "spacing": gap, "thomson": unit, "min_separation": min_sep}
        text = (
            f"{n} drones on the sphere r_a = {_num(r_a)} m settle {_num(gap)} m apart "
            f"(Thomson spacing {_num(unit)}·r_a)"
        )
        if gap < min_sep:
            out.append(
                Finding(
                    ERROR,
                    "laws.r_a",
                    f"{text}, less than envelope.min_separation {_num(min_sep)} m: the "
                    "envelope's separation stage blocks the formation",
                    name,
                    values,
                )
            )
        elif gap < 2.0 * min_sep:
            out.append(
                Finding(
                    WARNING,
                    "laws.r_a",
                    f"{text}, less than twice envelope.min_separation {_num(min_sep)} m: the "
                    "separation stage acts while the formation moves",
                    name,
                    values,
                )
            )
    if s.formation.mode == "leader" and r_a < min_sep:
        out.append(
            Finding(
                ERROR,
                "laws.r_a",
                f"the leader at the centre is r_a = {_num(r_a)} m from every member, less than "
                f"envelope.min_separation {_num(min_sep)} m",
                name,
                {"r_a": r_a, "min_separation": min_sep},
            )
        )
    return out


def check_leader(s: Scenario) -> list[Finding]:
    """A leader index within the vehicles in leader mode; keys that the mode ignores."""
    name = "leader"
    f = s.formation
    if f.mode == "leader":
        if not 0 <= f.leader < s.n_vehicles:
            return [
                Finding(
                    ERROR,
                    "formation.leader",
                    f"index {f.leader} but only {s.n_vehicles} vehicles (0-based)",
                    name,
                    {"leader": float(f.leader), "n": float(s.n_vehicles)},
                )
            ]
        start = s.vehicles[f.leader].position
        if f.centre_start not in ((0.0, 0.0, 0.0), start):
            return [
                Finding(
                    WARNING,
                    "formation.centre_start",
                    f"is unused in leader mode: the centre is vehicles[{f.leader}], which starts "
                    f"at ({', '.join(_num(x) for x in start)})",
                    name,
                )
            ]
    elif f.leader != 0:
        return [
            Finding(
                WARNING,
                "formation.leader",
                f"is unused in virtual mode (formation.leader = {f.leader}): the centre is "
                'virtual; set formation.mode = "leader" to fly a leader',
                name,
            )
        ]
    return []


def camera_sees(viewpoints: Array, target: Array, terrain: float, camera: CameraConfig) -> bool:
    """True when a camera at any of viewpoints (K, 3) sees the ground point target (2,) at
    z = terrain (`vehicle_link.laws.camera.visible`)."""
    seen, _ = visible(viewpoints, np.array([[target[0], target[1], terrain]]), camera)
    return bool(seen.any())


def _orbit_viewpoints(centre_xy: Array, r_d: float, r_a: float, altitude: float) -> Array:
    """Points of the sphere r_a around every centre on the circle r_d around centre_xy."""
    a = np.linspace(0.0, 2.0 * np.pi, _ORBIT_POINTS, endpoint=False)
    centres = np.column_stack(
        [centre_xy[0] + r_d * np.cos(a), centre_xy[1] + r_d * np.sin(a), np.full_like(a, altitude)]
    )
    sphere = r_a * fibonacci_sphere(_SPHERE_POINTS)
    return np.asarray((centres[:, None, :] + sphere[None]).reshape(-1, 3), dtype=float)


def check_camera(s: Scenario, camera: CameraConfig = CAMERA) -> list[Finding]:
    """A camera (by default `CAMERA`, the emulator's) can see a target:
    at the start without a `[tracking] cue` (else the formation waits); from the orbit
    around the cue; from the orbit around the target (else the track is lost there)."""
    name = "camera"
    out: list[Finding] = []
    terrain, r_a, r_d, h = s.terrain_height, s.laws.r_a, s.guidance.r_d, s.guidance.altitude
    max_range = camera.max_range
    cam = f"{_num(math.degrees(camera.half_fov))}° half-angle, {_num(max_range)} m range"
    tracks = _tracks(s)
    starts = s.start_positions()
    centre, centre_key = _waiting_centre(s)
    waiting = centre + r_a * fibonacci_sphere(_SPHERE_POINTS)
    if s.tracking.cue is None:
        at_start = np.vstack([starts, waiting])
        if not any(camera_sees(at_start, tr.p[0], terrain, camera) for tr in tracks):
            dist = [float(np.hypot(*(starts[:, :2] - tr.p[0]).T).min()) for tr in tracks]
            j = int(np.argmin(dist))
            reach = float(footprint(float(starts[:, 2].max()) - terrain, camera))
            later = [
                float(tr.t[k])
                for tr in tracks
                for k in range(len(tr.t))
                if camera_sees(waiting, tr.p[k], terrain, camera)
            ]
            until = (
                f"until a target comes into view (t = {_num(min(later))} s on its track)"
                if later
                else "and no target's track comes into view within the scenario"
            )
            out.append(
                Finding(
                    WARNING,
                    "tracking.cue",
                    f"no camera sees a target at the start: targets[{j}] is {_num(dist[j])} m "
                    f"from the nearest vehicle, beyond every camera's footprint "
                    f"({cam}: {_num(max(reach, 0.0))} m from the highest start); with no "
                    f"tracking.cue the formation waits around {centre_key} {until}",
                    name,
                    {"distance": dist[j], "footprint": max(reach, 0.0)},
                )
            )
    else:
        cue = np.array(s.tracking.cue, dtype=float)
        around_cue = _orbit_viewpoints(cue, r_d, r_a, h)
        if not any(camera_sees(around_cue, tr.p[0], terrain, camera) for tr in tracks):
            dist = [float(np.hypot(*(tr.p[0] - cue))) for tr in tracks]
            j = int(np.argmin(dist))
            reach = r_d + r_a + max(float(footprint(h - terrain, camera)), 0.0)
            out.append(
                Finding(
                    WARNING,
                    "tracking.cue",
                    f"targets[{j}] starts {_num(dist[j])} m from the cue {_xy(cue)}, beyond the "
                    f"cameras' reach from the orbit around it (about r_d + r_a + footprint = "
                    f"{_num(reach)} m, {cam}): the formation orbits the cue without seeing it",
                    name,
                    {"distance": dist[j], "reach": reach},
                )
            )
    height = h - terrain
    if height - r_a > max_range:
        out.append(
            Finding(
                WARNING,
                "guidance.altitude",
                f"the formation flies {_num(height)} m above the terrain, beyond the cameras' "
                f"range ({cam}): no camera ever sees the target",
                name,
                {"height": height, "range": max_range},
            )
        )
    elif not camera_sees(_orbit_viewpoints(np.zeros(2), r_d, r_a, h), np.zeros(2), terrain, camera):
        reach = max(float(footprint(np.array([height - r_a, height]), camera).max()), 0.0)
        out.append(
            Finding(
                WARNING,
                "guidance.r_d",
                f"from the orbit (r_d = {_num(r_d)} m, sphere r_a = {_num(r_a)} m, "
                f"{_num(height)} m above the terrain) no camera sees the target: the drones are "
                f"at least {_num(max(r_d - r_a, 0.0))} m off it, the footprint about "
                f"{_num(reach)} m ({cam}): the track is lost on the orbit",
                name,
                {"r_d": r_d, "r_a": r_a, "height": height, "footprint": reach},
            )
        )
    return out


Check = Callable[[Scenario], list[Finding]]

#: Every check, in the order their findings are reported (errors first, then warnings).
CHECKS: tuple[Check, ...] = (
    check_geofence,
    check_altitude_band,
    check_obstacles,
    check_starts,
    check_speeds,
    check_loop_rate,
    check_vehicle_response,
    check_spacing,
    check_leader,
    check_camera,
)


def check(scenario: Scenario) -> list[Finding]:
    """Every finding of every check: errors first, then warnings, each in check order."""
    findings = [f for c in CHECKS for f in c(scenario)]
    return errors(findings) + warnings(findings)
