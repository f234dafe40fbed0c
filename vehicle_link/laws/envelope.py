"""The safety envelope, always applied last to velocity setpoints (SPEC §3).

Velocities are ENU m/s, positions mission-frame metres. Position limits are enforced on
the position predicted `horizon` seconds ahead, q = p + v·horizon: a q outside the altitude
band or the geofence is replaced by its nearest point inside (so a drone already outside is
sent back in), and the velocity becomes (q - p)/horizon. Stages run in a fixed order; each
stage that changes a setpoint sets its flag in `EnvelopeResult.clipped`:

    non-finite -> hold (zero)  >  separation  >  geofence  >  altitude  >  speed limits

A drone whose position or setpoint is not finite is held (zero velocity) and skips the
other stages. The speed stage only scales or clips towards zero, so it never undoes the
position limits (the fences and the band are convex and contain the drone).

Separation is predictive too, and relative: in the frame moving with the mean velocity
w = (u_n + u_m)/2 of a pair (u: the drones' current velocities), drone n closes on
neighbour m, r metres away, at most at c = max(r - d_min, 0) / (2·horizon) m/s
(d_min = `min_separation`): its half of the gap above d_min over the horizon. Two drones
obeying it cannot predict to come nearer than d_min; a pair closing fast brakes early
enough for the vehicles' lag, a formation translating together is not slowed, and a drone
flees a neighbour that comes at it without obeying. It is enforced as far as the later,
harder limits allow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from vehicle_link.laws.checks import require_finite, require_nonnegative, require_positive
from vehicle_link.laws.neighbours import DENSE_LIMIT, NeighbourSearch, ordered_pairs

#: Rounds of cyclic projection before two fences at once fall back to bisection.
_PROJECTION_ROUNDS = 4
#: Separation: at most this many rounds of cyclic projection onto the neighbours' bounds
#: (they converge geometrically; two bounds at a sharp angle take tens of rounds), and the
#: excess (m/s) below which a bound counts as met.
_SEPARATION_ROUNDS = 64
_SEPARATION_TOLERANCE = 1e-9
_BISECTION_STEPS = 30
#: Separation: past this many drones to project, those with up to 2**_NARROWEST_CLASS
#: bounds are projected in one batch, the others in batches of widths up to each next
#: power of two (less padding to carry, for a batch's fixed cost).
_BATCHED_ROWS = 256
_NARROWEST_CLASS = 4

Array = NDArray[np.float64]


class Clip(IntEnum):
    """Column index of each envelope stage in `EnvelopeResult.clipped`."""

    NONFINITE = 0
    SEPARATION = 1
    GEOFENCE = 2
    ALTITUDE = 3
    SPEED_H = 4
    SPEED_V = 5


@dataclass(frozen=True)
class Envelope:
    """Limits: speeds in m/s, altitudes (ENU z) and distances in m, horizon in s,
    max_accel (m/s^2) bounds the acceleration feed-forward sent with a setpoint.

    fence_radius/fence_centre: optional cylinder geofence; fence_polygon: optional convex
    polygon (M, 2) of (x, y) vertices in either winding order.
    """

    max_speed_h: float
    max_speed_v: float
    altitude_floor: float
    altitude_ceiling: float
    min_separation: float = 0.0
    horizon: float = 1.0
    max_accel: float = 3.0
    fence_radius: float | None = None
    fence_centre: tuple[float, float] = (0.0, 0.0)
    fence_polygon: Array | None = None
    _edges: tuple[Array, Array] | None = field(default=None, init=False, repr=False)
    _band: Array = field(
        default_factory=lambda: np.zeros((2, 1)), init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        require_positive(self, "max_speed_h", "max_speed_v", "horizon", "max_accel")
        require_nonnegative(self, "min_separation")
        require_finite(self, "altitude_floor", "altitude_ceiling")
        if self.altitude_floor >= self.altitude_ceiling:
            raise ValueError(
                f"altitude_floor: {self.altitude_floor} must be below "
                f"altitude_ceiling {self.altitude_ceiling}"
            )
        if self.fence_radius is not None:
            require_positive(self, "fence_radius")
        band = np.array([[self.altitude_floor], [self.altitude_ceiling]], dtype=float)
        object.__setattr__(self, "_band", band)
        if self.fence_polygon is not None:
            object.__setattr__(self, "_edges", _polygon_edges(self.fence_polygon))

    def inside_fence(self, xy: Array) -> NDArray[np.bool_]:
        """True where horizontal positions xy (N, 2) are inside every geofence."""
        xy = np.asarray(xy, dtype=float)
        ok = np.ones(xy.shape[0], dtype=bool)
        if self.fence_radius is not None:
            ok &= np.hypot(*(xy - self.fence_centre).T) <= self.fence_radius
        if self._edges is not None:
            normals, offsets = self._edges
            ok &= np.all(xy @ normals.T <= offsets, axis=1)
        return ok


def _polygon_edges(vertices: Array) -> tuple[Array, Array]:
    """Outward unit normals (M, 2) and offsets (M,) of a convex polygon: inside is n·x <= d."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ValueError("fence_polygon: needs at least 3 (x, y) vertices")
    if not np.all(np.isfinite(v)):
        raise ValueError("fence_polygon: vertices must be finite")
    edges = np.roll(v, -1, axis=0) - v
    cross = (
        edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, 0)[:, 0]
    )
    if np.any(np.hypot(edges[:, 0], edges[:, 1]) == 0):
        raise ValueError("fence_polygon: has repeated consecutive vertices")
    if not (np.all(cross > 0) or np.all(cross < 0)):
        raise ValueError("fence_polygon: must be convex with no collinear vertices")
    sign = 1.0 if np.all(cross > 0) else -1.0  # counter-clockwise: outward normal is (dy, -dx)
    normals = sign * np.column_stack([edges[:, 1], -edges[:, 0]])
    normals /= np.hypot(normals[:, 0], normals[:, 1])[:, None]
    return normals, np.einsum("ij,ij->i", normals, v)


@dataclass(frozen=True)
class EnvelopeResult:
    """v: (N, 3) safe velocities; clipped: (N, len(Clip)) flags, one column per stage."""

    v: Array
    clipped: NDArray[np.bool_]


def closing_limit(r: Array | float, min_sep: float, horizon: float) -> Array:
    """c (m/s): the largest speed at which one drone may close on neighbours at distances
    r (m), relative to the pair's mean velocity: half the gap above the minimum separation
    min_sep (m) over horizon (s)."""
    gap: Array = np.maximum(r - min_sep, 0.0)
    return gap / (2.0 * horizon)


def _pair_bounds(
    p: Array,
    u: Array | None,
    v: Array,
    speed: Array,
    i: NDArray[np.intp],
    j: NDArray[np.intp],
    env: Envelope,
    mutual: bool,
    offsets: tuple[Array, Array] | None = None,
) -> tuple[Array, Array, Array, Array]:
    """For the pairs (i_k, j_k) (setpoints v of norms speed; u the current velocities,
    None: at rest; offsets: p_i - p_j and its squared norm per pair, if known): unit
    vectors e (K, 3) from i_k towards j_k (exactly coincident drones are split along ∓x by
    index order); and, for drone i_k bounded by neighbour j_k, then (mutual) for j_k
    bounded by i_k along -e, concatenated: the bounds b on v_n·e (closing limit plus the
    pair's mean velocity w along e), v_n·e itself, and |v_n| + |w|, which a bound must be
    below to bind."""
    if offsets is None:
        d = np.take(p, j, axis=0) - np.take(p, i, axis=0)  # take: a faster gather of rows
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
    else:
        d, r = -offsets[0], np.sqrt(offsets[1])
    coincident = r == 0.0
    if coincident.any():
        d[coincident] = 0.0
        d[coincident, 0] = np.where(i[coincident] < j[coincident], 1.0, -1.0)
    e = d / np.where(coincident, 1.0, r)[:, None]
    b = b_back = closing_limit(r, env.min_separation, env.horizon)
    reach, reach_back = speed[i], speed[j]
    if u is not None:
        w = 0.5 * (np.take(u, i, axis=0) + np.take(u, j, axis=0))
        along_w = np.einsum("ij,ij->i", w, e)
        b, b_back = b + along_w, b - along_w
        w_speed = np.sqrt(np.einsum("ij,ij->i", w, w))
        reach, reach_back = reach + w_speed, reach_back + w_speed
    along = np.einsum("ij,ij->i", e, np.take(v, i, axis=0))
    if not mutual:
        return e, b, along, reach
    back = -np.einsum("ij,ij->i", e, np.take(v, j, axis=0))
    return (
        e,
        np.concatenate([b, b_back]),
        np.concatenate([along, back]),
        np.concatenate([reach, reach_back]),
    )


#: The faces an active-set step may land on: subsets of (the up to three active bounds,
#: slots 0-2, and the most violated one, slot 3) that contain the most violated one, by
#: size; a step takes the nearest, the first of equals in this order.
_FACES = ((3,), (0, 3), (1, 3), (2, 3), (0, 1, 3), (0, 2, 3), (1, 2, 3))


@lru_cache(maxsize=16)
def _faces_of(present: tuple[bool, ...]) -> tuple[tuple[NDArray[np.intp], ...], NDArray[np.intp]]:
    """The faces whose slots some row fills (present: per slot), grouped by size as (G, size)
    slot arrays, and all of them as a (faces, 3) table padded with -1."""
    faces = [face for face in _FACES if all(present[s] for s in face)]
    groups = tuple(np.array([face for face in faces if len(face) == size]) for size in (1, 2, 3))
    table = np.full((len(faces), 3), -1, dtype=np.intp)
    for row, face in enumerate(faces):
        table[row, : len(face)] = face
    return tuple(g for g in groups if g.size), table


def _dots(e: Array, v: Array) -> Array:
    """e[l, k]·v[l] for stacked vectors e (L, K, 3) and v (L, 3): (L, K)."""
    dots: Array = np.einsum("lkj,lj->lk", e, v)
    return dots


def _face_points(v0: Array, e: Array, b: Array) -> tuple[Array, NDArray[np.bool_]]:
    """Projections of v0 (L, 3) onto the planes' intersections e (L, F, 3) · v = b (L, F)
    (F <= 3 planes of unit normals), and which exist (the normals are independent)."""
    r = _dots(e, v0) - b
    if e.shape[1] == 1:
        return v0 - r * e[:, 0], np.ones(v0.shape[0], dtype=bool)
    if e.shape[1] == 2:  # the 2 x 2 Gram matrix [[1, c], [c, 1]] inverted in closed form
        c = np.einsum("lj,lj->l", e[:, 0], e[:, 1])
        det = 1.0 - c * c
        solvable = det > 1e-12
        det = np.where(solvable, det, 1.0)
        lam = np.column_stack([r[:, 0] - c * r[:, 1], r[:, 1] - c * r[:, 0]]) / det[:, None]
        return v0 - np.einsum("lfj,lf->lj", e, lam), solvable
    gram = np.einsum("lfj,lgj->lfg", e, e)
    solvable = np.abs(np.linalg.det(gram)) > 1e-12
    gram[~solvable] = np.eye(e.shape[1])
    lam = np.linalg.solve(gram, r[..., None])[..., 0]
    return v0 - np.einsum("lfj,lf->lj", e, lam), solvable


def _face_candidates(
    v0: Array, e_s: Array, b_s: Array, filled: NDArray[np.bool_]
) -> tuple[Array, NDArray[np.bool_], NDArray[np.intp]]:
    """The projections (faces, L, 3) of v0 (L, 3) onto every face of its slots' planes
    e_s (L, 4, 3) · v = b_s (L, 4) that some row fills (`filled` (L, 4)), which exist for
    each row (faces, L), and the faces' slots (faces, 3), padded with -1."""
    groups, table = _faces_of(tuple(np.any(filled, axis=0).tolist()))
    points, exists = [], []
    for faces in groups:  # (G, size) slot indices
        n_faces, size = faces.shape
        fills = filled[:, faces].all(axis=2).T  # (G, L): the rows that fill each face
        e = e_s[:, faces].transpose(1, 0, 2, 3).reshape(-1, size, 3)
        b = b_s[:, faces].transpose(1, 0, 2).reshape(-1, size)
        point = np.concatenate([v0] * n_faces)
        solvable = fills.flatten()
        if solvable.all():
            point, solvable = _face_points(point, e, b)
        else:  # projected where filled only (elsewhere: not a candidate)
            on = np.flatnonzero(solvable)
            point[on], solvable[on] = _face_points(point[on], e[on], b[on])
        points.append(point.reshape(n_faces, *v0.shape))
        exists.append(fills & solvable.reshape(n_faces, -1))
    return np.concatenate(points), np.concatenate(exists), table


def _project_halfspaces(v0: Array, e: Array, b: Array) -> Array:
    """The nearest point v to each v0[i] (R, 3) with v·e[i, k] <= b[i, k] for every k
    (e (R, K, 3) unit vectors, b (R, K); padding slots have b = +inf).

    A dual active-set method: from v = v0, add the most violated bound and move v to the
    nearest point of the polyhedron of the active bounds and that one (the nearest of its
    faces' projections that meets them); in three dimensions at most three bounds stay
    active, and |v - v0| grows at every step, so it ends. Bounds that cannot all be met
    (neighbours coming at the drone from opposite sides) leave the last point reached or a
    hold (zero velocity), whichever exceeds its worst bound less."""
    v = np.array(v0, dtype=float)
    active = np.full((v.shape[0], 3), -1, dtype=np.intp)
    live = np.arange(v.shape[0])
    met = np.zeros(v.shape[0], dtype=bool)  # left with every bound but the active ones met
    for step in range(_SEPARATION_ROUNDS):
        every = live.size == v.shape[0]  # no copies of e and b while every row is live
        e_l, b_l, act = (e, b, active) if every else (np.take(e, live, 0), b[live], active[live])
        excess = _dots(e_l, v if every else v[live]) - b_l
        if step:  # every live row has an active bound from the first step on
            held_row, held_slot = np.nonzero(act >= 0)
            excess[held_row, act[held_row, held_slot]] = -np.inf  # on their planes
        worst = np.argmax(excess, axis=1)
        keep = excess.max(axis=1) > _SEPARATION_TOLERANCE
        met[live[~keep]] = True
        live, worst = live[keep], worst[keep]
        if live.size == 0:
            break
        if not step:  # the first step: onto the plane of the most violated bound
            e_w, b_w = e[live, worst][:, None], b[live, worst][:, None]
            point, _ = _face_points(v0[live], e_w, b_w)
            moved = (_dots(e_w, point) - b_w <= _SEPARATION_TOLERANCE)[:, 0]
            v[live[moved]] = point[moved]
            active[live, 0] = np.where(moved, worst, -1)
            live = live[moved]
            continue
        slots = np.concatenate([active[live], worst[:, None]], axis=1)  # (L, 4), -1: none
        filled = slots >= 0
        index = np.where(filled, slots, 0)
        e_s, b_s = e[live[:, None], index], b[live[:, None], index]
        point, ok, table = _face_candidates(v0[live], e_s, b_s, filled)
        # the nearest candidate meeting the slots' bounds, the first of equals
        count, lanes = point.shape[0], np.arange(live.size)
        flat = point.reshape(-1, 3)
        tiled_e = np.concatenate([e_s] * count)
        tiled_b = np.concatenate([np.where(filled, b_s, np.inf)] * count)
        meets = _dots(tiled_e, flat) - tiled_b <= _SEPARATION_TOLERANCE
        gap = np.sum((point - v0[live]) ** 2, axis=2)
        gap = np.where(ok & meets.all(axis=1).reshape(ok.shape), gap, np.inf)
        pick = np.argmin(gap, axis=0)
        moved = np.isfinite(gap[pick, lanes])  # no face meets them all: they cannot be met
        face = table[pick]
        chosen = np.where(face >= 0, slots[lanes[:, None], np.maximum(face, 0)], -1)
        v[live[moved]] = point[pick, lanes][moved]
        active[live] = np.where(moved[:, None], chosen, -1)
        live = live[moved]
    # The worst excess over every bound; where the others were met, over the active ones.
    rows = np.arange(v.shape[0])[:, None]
    held = np.where(active >= 0, active, 0)
    b_held = np.where(active >= 0, b[rows, held], np.inf)
    worst_excess = np.max(_dots(e[rows, held], v) - b_held, axis=1, initial=0.0)
    rest = np.flatnonzero(~met)
    if rest.size:
        worst_excess[rest] = np.max(_dots(e[rest], v[rest]) - b[rest], axis=1, initial=0.0)
    over = np.flatnonzero(worst_excess > _SEPARATION_TOLERANCE)
    if over.size:
        tolerated = np.maximum(np.max(-b[over], axis=1, initial=0.0), _SEPARATION_TOLERANCE)
        v[over[worst_excess[over] > tolerated]] = 0.0
    return v


def _separate(
    p: Array,
    v: Array,
    u: Array | None,
    i: NDArray[np.intp],
    j: NDArray[np.intp],
    env: Envelope,
    mutual: bool,
    offsets: tuple[Array, Array] | None = None,
) -> tuple[Array, NDArray[np.bool_]]:
    """The setpoints v (N, 3) with every drone closing on its candidate neighbours at most
    at their `closing_limit` in each pair's mean frame (u: current velocities, None: at
    rest); and which setpoints changed. The candidates: drone i_k is bounded by neighbour
    j_k, and (mutual) j_k by i_k; not mutual, the pairs come sorted by i, then j. offsets:
    p_i - p_j and its squared norm per pair, if known (`NeighbourSearch.near`).

    Only a drone with a violated bound changes: one meeting every bound is its own nearest
    point. Of its bounds, those at or above |v_n| + |w| are left out; and where a hold
    meets every bound the nearest point is no farther from v_n than the hold, |v_n|, so a
    bound that no velocity within |v_n| of v_n exceeds cannot matter either."""
    count = p.shape[0]
    flags = np.zeros(count, dtype=bool)
    speed = np.sqrt(np.einsum("ij,ij->i", v, v))
    e, b, along, reach = _pair_bounds(p, u, v, speed, i, j, env, mutual, offsets)
    violated = along - b > _SEPARATION_TOLERANCE
    if not violated.any():
        return v, flags
    n, m = (np.concatenate([i, j]), np.concatenate([j, i])) if mutual else (i, j)
    binding = b < reach
    moving = np.zeros(count, dtype=bool)
    moving[n[violated]] = True
    hold_unsafe = np.zeros(count, dtype=bool)  # some binding bound excludes the hold
    hold_unsafe[n[binding & (b < 0.0)]] = True
    reached = along + speed[n] >= b - _SEPARATION_TOLERANCE
    keep = np.flatnonzero(binding & moving[n] & (reached | hold_unsafe[n]))
    if mutual:  # by drone, then by neighbour (the pairs (i, j) come sorted so otherwise)
        keep = keep[np.argsort(n[keep] * count + m[keep])]
    e_kept = np.take(e, keep % i.size, axis=0)
    if mutual:  # j_k bounded by i_k along -e
        np.negative(e_kept, out=e_kept, where=(keep >= i.size)[:, None])
    owner = n[keep]  # sorted: each drone's bounds in a run
    first = np.flatnonzero(np.concatenate([[True], owner[1:] != owner[:-1]]))
    per_row = np.diff(np.concatenate([first, [keep.size]]))
    b_kept = b[keep]
    out = v.copy()
    classes = np.maximum(np.ceil(np.log2(per_row)), _NARROWEST_CLASS)
    if first.size < _BATCHED_ROWS:
        classes[:] = _NARROWEST_CLASS  # one batch
    for width_class in sorted(set(classes.tolist())):
        group = np.flatnonzero(classes == width_class)
        counts = per_row[group]
        width, total = int(counts.max()), int(counts.sum())
        within = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
        entry = np.repeat(first[group], counts) + within
        slot = np.repeat(np.arange(group.size) * width, counts) + within
        e_rk = np.zeros((group.size * width, 3))
        b_rk = np.full(group.size * width, np.inf)
        e_rk[slot], b_rk[slot] = e_kept[entry], b_kept[entry]
        rows = owner[first[group]]
        shape = (group.size, width)
        out[rows] = _project_halfspaces(v[rows], e_rk.reshape(*shape, 3), b_rk.reshape(shape))
        flags[rows] = np.any(out[rows] != v[rows], axis=1)
    return out, flags


def _closing_bound(v: Array, u: Array | None) -> float:
    """S (m/s): no drone with setpoint v_n closes on a neighbour faster than this in their
    pair's mean frame: |v_n - w| <= |v_n - u_n| + |u_n - u_m|/2 <= max|v - u| + max|u - u_0|
    (u: current velocities, u_0 drone 0's; max|v| at rest)."""
    if u is None:
        return math.sqrt(np.einsum("ij,ij->i", v, v).max())
    closing, spread = v - u, u - u[0]
    fastest = math.sqrt(np.einsum("ij,ij->i", closing, closing).max())
    return fastest + math.sqrt(np.einsum("ij,ij->i", spread, spread).max())


def _separate_swarm(
    p: Array, v: Array, u: Array | None, env: Envelope, search: NeighbourSearch
) -> tuple[Array, NDArray[np.bool_] | None]:
    """`_separate` over the pairs that matter. A bound can be exceeded only where its
    closing limit c(r) is below S (`_closing_bound`): none where the nearest pair's is, up
    to DENSE_LIMIT drones (then every ordered pair is taken); beyond, the pairs within
    d_min + 2·horizon·S (a k-d tree), and, if one is exceeded, every pair of its drones that
    can bind, within d_min + 2·horizon·(max|v| + 2·max|u|) (b = c + w·e binds below
    |v_n| + |w|, so only where c < |v_n| + 2|w|). Returns the setpoints and the rows
    changed (None: none)."""
    count = p.shape[0]
    unchanged = v, None  # no setpoint changed
    speed_bound = _closing_bound(v, u)
    if count <= DENSE_LIMIT:
        d = p[:, None, :] - p[None, :, :]
        gaps = np.einsum("ijk,ijk->ij", d, d)
        gaps.flat[:: count + 1] = np.inf  # not a drone and itself
        if closing_limit(math.sqrt(gaps.min()), env.min_separation, env.horizon) > speed_bound:
            return unchanged
        return _separate(p, v, u, *ordered_pairs(count), env, mutual=False)
    near = env.min_separation + 2.0 * env.horizon * speed_bound
    pairs, offsets, gaps = search.near(near)
    fastest = math.sqrt(np.einsum("ij,ij->i", v, v).max())
    if u is not None:
        fastest += 2.0 * math.sqrt(np.einsum("ij,ij->i", u, u).max())
    binding = env.min_separation + 2.0 * env.horizon * fastest
    if pairs.size and binding > near:
        i, j = pairs[:, 0], pairs[:, 1]
        speed = np.sqrt(np.einsum("ij,ij->i", v, v))
        _, b, along, _ = _pair_bounds(p, u, v, speed, i, j, env, True, (offsets, gaps))
        exceeded = np.concatenate([i, j])[along - b > _SEPARATION_TOLERANCE]
        if exceeded.size == 0:
            return unchanged
        moving = np.zeros(count, dtype=bool)
        moving[exceeded] = True
        pairs, offsets, gaps = search.near(binding)
        kept = moving[pairs[:, 0]] | moving[pairs[:, 1]]
        pairs, offsets, gaps = pairs[kept], offsets[kept], gaps[kept]
    if pairs.size == 0:
        return unchanged
    return _separate(p, v, u, pairs[:, 0], pairs[:, 1], env, True, (offsets, gaps))


def _project_disc(q: Array, centre: tuple[float, float], radius: float) -> Array:
    """Nearest points of the disc |x - centre| <= radius to the points q (N, 2)."""
    rel = q - centre
    r = np.hypot(rel[:, 0], rel[:, 1])
    scale = np.minimum(1.0, radius / np.maximum(r, 1e-300))
    return np.asarray(centre + rel * scale[:, None], dtype=float)


def _project_polygon(q: Array, vertices: Array, edges: tuple[Array, Array]) -> Array:
    """Nearest points of a convex polygon (vertices (M, 2)) to the points q (N, 2)."""
    normals, offsets = edges
    inside = np.all(q @ normals.T <= offsets, axis=1)
    a = vertices
    ab = np.roll(vertices, -1, axis=0) - a
    t = np.einsum("nmk,mk->nm", q[:, None, :] - a[None], ab) / np.einsum("mk,mk->m", ab, ab)
    closest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]  # (N, M, 2)
    gap = np.einsum("nmk,nmk->nm", closest - q[:, None, :], closest - q[:, None, :])
    nearest = closest[np.arange(q.shape[0]), np.argmin(gap, axis=1)]
    return np.asarray(np.where(inside[:, None], q, nearest), dtype=float)


def _fence(env: Envelope, p: Array, v: Array) -> tuple[Array, NDArray[np.bool_] | None]:
    """Keep the predicted horizontal position q = p + v T inside every geofence; returns
    the setpoints and the rows changed (None: none)."""
    xy, T = p[:, :2], env.horizon
    q = xy + v[:, :2] * T
    if env.fence_polygon is None and env.fence_radius is not None:
        rel = q - env.fence_centre
        if (rel * rel).sum(axis=1).max(initial=0.0) <= env.fence_radius**2:
            return v, None  # every prediction inside the disc
    rounds = _PROJECTION_ROUNDS if (env.fence_radius and env.fence_polygon is not None) else 1
    for _ in range(rounds):
        if env.fence_radius is not None:
            q = _project_disc(q, env.fence_centre, env.fence_radius)
        if env._edges is not None:
            q = _project_polygon(q, np.asarray(env.fence_polygon, dtype=float), env._edges)
    both = rounds > 1
    stuck = (~env.inside_fence(q) & env.inside_fence(xy)) if both else np.zeros(0, dtype=bool)
    if np.any(stuck):  # two fences: the largest safe fraction of the step, by bisection
        lo, hi = np.zeros(int(stuck.sum())), np.ones(int(stuck.sum()))
        start, step = xy[stuck], q[stuck] - xy[stuck]
        for _ in range(_BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            ok = env.inside_fence(start + mid[:, None] * step)
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        q[stuck] = start + lo[:, None] * step
    v = v.copy()
    new = (q - xy) / T
    flags = np.any(np.abs(new - v[:, :2]) > 1e-12, axis=1)
    v[flags, :2] = new[flags]
    return v, flags


def _velocities(u: Array | None, shape: tuple[int, ...]) -> Array | None:
    """Current velocities (N, 3), non-finite entries counted as at rest; None: all at rest."""
    if u is None:
        return None
    u = np.asarray(u, dtype=float).reshape(shape)
    return u if np.isfinite(u).all() else np.where(np.isfinite(u), u, 0.0)


def apply_envelope(
    p: Array,
    v: Array,
    env: Envelope,
    u: Array | None = None,
    neighbours: NeighbourSearch | None = None,
) -> EnvelopeResult:
    """Clip velocity setpoints v (N, 3) of drones at p (N, 3), flying at u (N, 3; default
    at rest), into the envelope; neighbours: a search over p to share (`NeighbourSearch`)."""
    p = np.asarray(p, dtype=float)
    v = np.array(v, dtype=float)
    u = _velocities(u, p.shape)
    clipped = np.zeros((v.shape[0], len(Clip)), dtype=bool)
    if not (np.isfinite(v).all() and np.isfinite(p).all()):
        bad = ~(np.all(np.isfinite(v), axis=1) & np.all(np.isfinite(p), axis=1))
        good = ~bad
        inner = apply_envelope(p[good], v[good], env, None if u is None else u[good])
        v[bad] = 0.0
        v[good] = inner.v
        clipped[good] = inner.clipped
        clipped[:, Clip.NONFINITE] = bad
        return EnvelopeResult(v=v, clipped=clipped)

    if env.min_separation > 0 and p.shape[0] > 1:
        search = neighbours or NeighbourSearch(p)
        v, separated = _separate_swarm(p, v, u, env, search)
        if separated is not None:
            clipped[:, Clip.SEPARATION] = separated
    return _limits(p, v, clipped, env)


def apply_envelope_row(
    p: Array, n: int, v: Array, env: Envelope, u: Array | None = None
) -> EnvelopeResult:
    """Row n of `apply_envelope(p, V, env, u)`, v (1, 3) being row n of V, in O(N): only
    the separation stage looks at the other drones (those of p with a finite position; the
    full evaluation also skips a drone whose own setpoint is not finite). Returns one row."""
    p = np.asarray(p, dtype=float)
    v = np.array(v, dtype=float).reshape(1, 3)
    own = p[n : n + 1]
    clipped = np.zeros((1, len(Clip)), dtype=bool)
    if not (np.isfinite(v).all() and np.isfinite(own).all()):
        clipped[0, Clip.NONFINITE] = True
        return EnvelopeResult(v=np.zeros((1, 3)), clipped=clipped)
    if env.min_separation > 0 and p.shape[0] > 1:
        others = np.all(np.isfinite(p), axis=1)
        others[n] = False
        ms = np.flatnonzero(others)
        if ms.size:
            full = np.zeros_like(p)
            full[n] = v[0]
            u_all = _velocities(u, p.shape)
            new, changed = _separate(p, full, u_all, np.full_like(ms, n), ms, env, mutual=False)
            clipped[0, Clip.SEPARATION] = changed[n]
            v[0] = new[n]
    return _limits(own, v, clipped, env)


def _limits(p: Array, v: Array, clipped: NDArray[np.bool_], env: Envelope) -> EnvelopeResult:
    """The per-drone stages after separation: geofence, altitude band, speed limits."""
    if env.fence_radius is not None or env._edges is not None:
        v, fenced = _fence(env, p, v)
        if fenced is not None:
            clipped[:, Clip.GEOFENCE] = fenced

    vz = v[:, 2]
    lowest, highest = (env._band - p[:, 2]) / env.horizon  # floor and ceiling over the horizon
    safe_vz = np.minimum(np.maximum(vz, lowest), highest)
    clipped[:, Clip.ALTITUDE] = safe_vz != vz
    v[:, 2] = safe_vz

    speed_h = np.hypot(v[:, 0], v[:, 1])
    over = speed_h > env.max_speed_h
    if over.any():
        v[over, :2] *= (env.max_speed_h / speed_h[over])[:, None]
        clipped[:, Clip.SPEED_H] = over
    vz = v[:, 2]
    safe_vz = np.minimum(np.maximum(vz, -env.max_speed_v), env.max_speed_v)
    clipped[:, Clip.SPEED_V] = safe_vz != vz
    v[:, 2] = safe_vz
    return EnvelopeResult(v=v, clipped=clipped)
