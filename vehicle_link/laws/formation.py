"""Virtual-structure and behaviour laws (SPEC §3): sphere attraction, Coulomb repulsion.

All positions are in the mission frame (local ENU, metres); forces are returned in the
same frame and are used directly as velocity corrections (m/s) by the command law. The
Thomson energy and ratio that judge the formation live in `vehicle_link.laws.thomson` and
are re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vehicle_link.laws import thomson
from vehicle_link.laws.checks import require_nonnegative, require_positive
from vehicle_link.laws.neighbours import NeighbourSearch

Array = NDArray[np.float64]

#: Fraction of r_a used to leave the unstable equilibrium p_n = p_c (see `sphere_attraction`).
CENTRE_ESCAPE = 1e-6
#: Distances below this (m) are floored in the repulsion law (see `coulomb_repulsion`).
MIN_PAIR_DISTANCE = 1e-3
#: Direction assigned to exactly coincident pairs; the lower index is pushed along -x, the
#: higher along +x, which keeps the law antisymmetric.
_COINCIDENT_AXIS = np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True)
class FormationGains:
    """Gains of the sphere and repulsion laws.

    r_a: sphere radius (m); k_s: sphere gain (1/(m^2 s)); k_r: repulsion gain (m^3/s);
    saturation: norm limit of F_s + F_r (m/s); r_cut: optional neighbour cut-off (m) of
    the repulsion law (see `coulomb_repulsion_cutoff`), None for the exact sum;
    radial_scale: α in (0, 1], the factor of the radial part of F_s + F_r (`scale_radial`;
    1: the paper's law).
    """

    r_a: float
    k_s: float
    k_r: float
    saturation: float
    r_cut: float | None = None
    radial_scale: float = 1.0

    def __post_init__(self) -> None:
        require_positive(self, "r_a", "k_s", "saturation", "radial_scale")
        require_nonnegative(self, "k_r")
        if self.r_cut is not None:
            require_positive(self, "r_cut")
        if self.radial_scale > 1.0:
            raise ValueError(f"radial_scale: must be <= 1, got {self.radial_scale!r}")

    @property
    def radial_stiffness(self) -> float:
        """K = 2 k_s r_a² α (1/s): the sphere loop's rate of return along the radius, the
        linearisation of F_s at |p_n - p_c| = r_a, radial part scaled by α."""
        return 2.0 * self.k_s * self.r_a**2 * self.radial_scale


#: Bound of K·(T + 2 d) for the sampled sphere loop (`delay_limited_gains`).
LOOP_DELAY_LIMIT = 1.0


def delay_limited_gains(
    gains: FormationGains, period: float, delay: float, limit: float = LOOP_DELAY_LIMIT
) -> FormationGains:
    """The gains a sampled sphere loop can fly with a vehicle that answers a velocity
    setpoint `delay` s late: radial_scale α = min(1, limit / (K (T + 2 d))), K = 2 k_s r_a²
    the radial stiffness (1/s), T the law period (s), d the vehicle's dead time (s). A
    sample-and-hold delays the loop by T/2 and the vehicle by d; K·(T/2 + d) ≤ 1/2 is the
    bound measured on the sampled loop with d = 0 (K·T ≤ 1 settles as at 50 Hz). Only the
    radial mode is that stiff: the tangential one, the repulsion arranging the drones on
    the sphere, is slower by orders of magnitude and keeps its gain."""
    K = replace(gains, radial_scale=1.0).radial_stiffness
    alpha = min(1.0, limit / (K * (period + 2.0 * delay)))
    return replace(gains, radial_scale=alpha * gains.radial_scale)


def scale_radial(force: Array, p: Array, p_c: Array, alpha: float) -> Array:
    """F with its component along the radius scaled: F + (α - 1)(F·u_n)u_n, u_n = (p_n -
    p_c)/|p_n - p_c| (zero for a drone at the centre). With F = F_s + F_r this is α F_s +
    α F_r,radial + F_r,tangential: the same zeros (the formation), its radial mode α times
    softer. force, p: (N, 3); p_c: (3,) or (N, 3); returns (N, 3)."""
    if alpha == 1.0:
        return force
    rel = np.asarray(p, dtype=float) - p_c
    norm = np.linalg.norm(rel, axis=-1, keepdims=True)
    u = np.divide(rel, norm, out=np.zeros_like(rel), where=norm > 0)
    return np.asarray(force + (alpha - 1.0) * np.sum(force * u, axis=-1, keepdims=True) * u)


def sphere_attraction(p: Array, p_c: Array, r_a: float, k_s: float) -> Array:
    """Sphere attraction F_s(n) = -k_s (p_n - p_c)(|p_n - p_c|^2 - r_a^2).

    p: (N, 3) drone positions p_n; p_c: (3,) or (N, 3) centre; returns (N, 3).
    Degenerate input: a drone exactly at the centre has no defined direction; it is pushed
    along +z (up) with the linearised magnitude k_s r_a^2 (CENTRE_ESCAPE r_a), so that the
    unstable equilibrium is left in about ln(1/CENTRE_ESCAPE) / (k_s r_a^2) seconds.
    """
    d: Array = np.asarray(p, dtype=float) - np.asarray(p_c, dtype=float)
    r2 = np.einsum("ij,ij->i", d, d)
    d *= -k_s
    d *= (r2 - r_a**2)[:, None]
    if not r2.all():
        d[r2 == 0.0] = [0.0, 0.0, k_s * r_a**3 * CENTRE_ESCAPE]
    return d


def _coincident_offsets(i: NDArray[np.intp], j: NDArray[np.intp]) -> Array:
    """Offsets p_i - p_j (M, 3) given to exactly coincident pairs (i, j): MIN_PAIR_DISTANCE
    along -x when i < j, along +x otherwise."""
    sign = np.where(i < j, -1.0, 1.0)[:, None]
    return np.asarray(MIN_PAIR_DISTANCE * sign * _COINCIDENT_AXIS, dtype=float)


def _pair_scale(r2: Array, k_r: float) -> Array:
    """k_r / (r max(r, MIN_PAIR_DISTANCE)^2) for squared pair distances r2 = r^2 > 0 (any
    shape; +inf gives 0): the factor of the offset d in each pair term k_r d / r^3."""
    scale = np.maximum(r2, MIN_PAIR_DISTANCE**2)
    scale *= np.sqrt(r2)
    return np.divide(k_r, scale, out=scale)


#: Rows of the exact repulsion summed at a time: its (3, rows, N) pair arrays stay in cache.
_REPULSION_BLOCK = 64


def coulomb_repulsion(p: Array, k_r: float) -> Array:
    """Coulomb repulsion F_r(n) = k_r Σ_{m≠n} (p_n - p_m) / |p_n - p_m|^3, exact O(N^2).

    p: (N, 3) positions; returns (N, 3). Degenerate input: a pair closer than
    MIN_PAIR_DISTANCE gets the finite magnitude k_r / MIN_PAIR_DISTANCE^2 (the command
    saturation then bounds it); an exactly coincident pair is split along ∓x by index
    order. The law stays antisymmetric (Newton's third law) in every case: each pair term
    is computed once, in a block of rows against the drones from that block on, and
    added to its row and subtracted from its column.
    """
    p = np.asarray(p, dtype=float)
    n = p.shape[0]
    if n < 2:
        return np.zeros_like(p)
    planes = np.ascontiguousarray(p.T)  # (3, N): one contiguous row per axis
    force = np.zeros((3, n))
    for start in range(0, n, _REPULSION_BLOCK):
        stop = min(start + _REPULSION_BLOCK, n)
        d = planes[:, start:stop, None] - planes[:, None, start:]  # p_i - p_j, j >= start
        r2 = (d * d).sum(axis=0)
        r2.flat[:: n - start + 1] = np.inf  # i = j: the block's diagonal
        if not r2.all():
            i, j = np.nonzero(r2 == 0.0)
            d[:, i, j] = _coincident_offsets(i + start, j + start).T
            r2[i, j] = MIN_PAIR_DISTANCE**2
        d *= _pair_scale(r2, k_r)
        force[:, start:stop] += d.sum(axis=2)
        if stop < n:
            force[:, stop:] -= d[:, :, stop - start :].sum(axis=1)
    return np.ascontiguousarray(force.T)


def coulomb_repulsion_cutoff(
    p: Array, k_r: float, r_cut: float, neighbours: NeighbourSearch | None = None
) -> Array:
    """F_r(n) restricted to neighbours closer than r_cut (m), O(N log N) with a k-d tree
    (`neighbours`: a search over p to share, default a new one).

    Error bound: each omitted neighbour contributes at most k_r / r_cut^2, so
    |F_r(n) - F_r_cutoff(n)| <= k_r * N_far(n) / r_cut^2 <= k_r (N - 1) / r_cut^2,
    with N_far(n) the number of drones at distance >= r_cut from drone n.
    Degenerate inputs are handled as in `coulomb_repulsion`.
    """
    p = np.asarray(p, dtype=float)
    n = p.shape[0]
    force = np.zeros_like(p)
    if n < 2:
        return force
    pairs, d, r2 = (neighbours or NeighbourSearch(p)).near(r_cut)
    if pairs.size == 0:
        return force
    i, j = pairs[:, 0], pairs[:, 1]
    coincident = r2 == 0.0
    if coincident.any():
        d, r2 = d.copy(), r2.copy()  # the search's arrays are shared
        d[coincident] = _coincident_offsets(i[coincident], j[coincident])
        r2[coincident] = MIN_PAIR_DISTANCE**2
    terms = d * _pair_scale(r2, k_r)[:, None]
    for axis in range(3):  # each term added to drone i and subtracted from drone j
        force[:, axis] = np.bincount(i, terms[:, axis], n) - np.bincount(j, terms[:, axis], n)
    return force


def coulomb_repulsion_row(p: Array, n: int, k_r: float, r_cut: float | None = None) -> Array:
    """Row n of `coulomb_repulsion` (r_cut None) or of `coulomb_repulsion_cutoff` (only
    the drones within r_cut m), in O(N): the repulsion on drone n alone, for an agent that
    needs its own setpoint only.

    p: (N, 3) positions; returns (1, 3). Degenerate inputs are handled as in
    `coulomb_repulsion`, with the same index-order split of coincident pairs.
    """
    p = np.asarray(p, dtype=float)
    others = np.delete(np.arange(p.shape[0]), n)
    d = p[n] - p[others]
    r2 = np.einsum("ij,ij->i", d, d)
    if r_cut is not None:
        near = np.sqrt(r2) <= r_cut
        others, d, r2 = others[near], d[near], r2[near]
    coincident = r2 == 0.0
    if coincident.any():
        d[coincident] = _coincident_offsets(np.full(int(coincident.sum()), n), others[coincident])
        r2[coincident] = MIN_PAIR_DISTANCE**2
    terms = d * _pair_scale(r2, k_r)[:, None]
    return np.asarray(terms.sum(axis=0, keepdims=True), dtype=float)


def saturation_scale(norm2: Any, limit: float) -> Any:
    """The factor of sat: limit / sqrt(max(|v|^2, limit^2)), 1 within the limit (exactly),
    limit / |v| beyond; norm2 = |v|^2, an array or a number (a NaN norm keeps 1); limit > 0.
    A number takes math's sqrt and the builtin max: quicker on one value, the same result."""
    if isinstance(norm2, float):
        return limit / math.sqrt(max(limit * limit, norm2))
    return limit / np.sqrt(np.fmax(norm2, limit * limit))


def saturate(v: Array, limit: float) -> Array:
    """sat(v): scale each row of v (N, D) down to norm <= limit (> 0); zero rows stay zero."""
    v = np.array(v, dtype=float)
    v *= saturation_scale((v * v).sum(axis=1), limit)[:, None]
    return v


#: The Thomson energy, its table of minima and the ratio E/E_min that judge a formation
#: (`vehicle_link.laws.thomson`), importable from here too.
THOMSON_MIN_ENERGY = thomson.THOMSON_MIN_ENERGY
thomson_energy = thomson.thomson_energy
thomson_ratio = thomson.thomson_ratio
