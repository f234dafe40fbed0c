"""The Thomson problem: N unit charges on the unit sphere at minimum energy (SPEC §3).

E(u) = Σ_{i<j} 1/|u_i - u_j| of unit vectors u_n (dimensionless); the formation laws settle
the drones into its minimum, E_min(N), and `thomson_ratio` E/E_min judges how close they
came. E_min is tabulated for N ≤ 20 (`THOMSON_MIN_ENERGY`) and computed above, up to
THOMSON_RELAX_MAX, by `thomson_points`' minimiser: a quasi-Newton (L-BFGS) descent on the
sphere from several deterministic starts, the lowest minimum kept.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Minimum Thomson energies Σ_{i<j} 1/|u_i - u_j| of N unit charges (N = 1 … 20).
THOMSON_MIN_ENERGY: dict[int, float] = {
    1: 0.0,
    2: 0.500000,
    3: 1.732051,
    4: 3.674234,
    5: 6.474691,
    6: 9.985281,
    7: 14.452977,
    8: 19.675288,
    9: 25.759987,
    10: 32.716950,
    11: 40.596451,
    12: 49.165253,
    13: 58.853231,
    14: 69.306363,
    15: 80.670244,
    16: 92.911655,
    17: 106.050405,
    18: 120.084467,
    19: 135.089468,
    20: 150.881568,
}
#: Largest N whose arrangement, and so E_min, is computed: a descent step costs O(N²) (every
#: pair) and N = 100 takes about 1 s from its 25 starts; beyond, the cost keeps growing
#: (about N³: more pairs and more steps) while the local minima multiply (about
#: exponentially in N), so the same starts would no longer reach the lowest reliably. Above
#: it `thomson_points` is the Fibonacci lattice, `thomson_spacing` an estimate and
#: `thomson_ratio` None.
THOMSON_RELAX_MAX = 100
#: Above THOMSON_RELAX_MAX, `thomson_spacing` is the hexagonal estimate times this factor
#: (measured 0.89–0.93 for N = 30 … 150).
THOMSON_LARGE_FACTOR = 0.85
#: Gaps |u_i - u_j| below this are floored, so E stays finite.
GAP_FLOOR = 1e-3
#: Pair gaps of a batched `thomson_energy` computed at a time (32 MB of float64).
_ENERGY_BLOCK = 4_000_000
#: Starts of the descent: the Fibonacci lattice and this many random arrangements (seeded).
_RANDOM_STARTS = 24
#: Gradient bounds (largest component) at which every start's descent stops, its energy
#: then a few 1e-6 above its minimum's (enough to rank them: minima closer than that are
#: equally good), and at which the lowest one's stops, its energy settled far below the
#: 6th decimal.
_SCREEN_TOL = 1e-3
_FORCE_TOL = 1e-7
#: L-BFGS: pairs remembered, Armijo constant, first step (largest move, in units of the
#: mean spacing sqrt(4π/N)), smallest step tried, steps at most.
_MEMORY = 8
_ARMIJO = 1e-4
_FIRST_STEP = 0.1
_MIN_STEP = 1e-6
_MAX_STEPS = 2000


def fibonacci_sphere(n: int) -> Array:
    """(n, 3) unit vectors spread evenly over the sphere: the Fibonacci (golden-angle)
    lattice, equal-area bands in z."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + np.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _unit_vectors(p: Array, p_c: Array) -> Array:
    """u_n = (p_n - p_c)/|p_n - p_c| for p (..., N, 3), p_c (..., 3); +z at the centre."""
    d = np.asarray(p, dtype=float) - np.asarray(p_c, dtype=float)[..., None, :]
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    return np.where(norm > 0, d / np.where(norm > 0, norm, 1.0), [0.0, 0.0, 1.0])


def _inverse_gaps(u: Array) -> Array:
    """1/max(|u_i - u_j|, GAP_FLOOR) for u (..., N, 3); returns (..., N, N), 0 on i = j."""
    r2 = np.zeros((*u.shape[:-1], u.shape[-2]))
    d = np.empty_like(r2)
    for axis in range(3):
        c = u[..., axis]
        np.subtract(c[..., :, None], c[..., None, :], out=d)
        d *= d
        r2 += d
    own = np.arange(u.shape[-2])
    r2[..., own, own] = np.inf
    np.maximum(r2, GAP_FLOOR**2, out=r2)
    np.sqrt(r2, out=r2)
    return np.divide(1.0, r2, out=r2)


def thomson_energy(p: Array, p_c: Array) -> Array:
    """Thomson energy E = Σ_{i<j} 1/|u_i - u_j| of the unit vectors u_n = (p_n - p_c)/|p_n - p_c|.

    p: (..., N, 3) positions, p_c: (..., 3) centres; returns E with shape (...).
    A drone exactly at the centre counts as u = +z (same convention as `sphere_attraction`).
    Gaps below GAP_FLOOR are floored, so E stays finite. The samples (...) are summed a
    block at a time, so a long run's (N, N) gap matrices never all sit in memory at once.
    """
    u = _unit_vectors(p, p_c)
    n = u.shape[-2]
    flat = u.reshape(math.prod(u.shape[:-2]), n, 3)
    energy = np.empty(flat.shape[0])
    block = max(1, _ENERGY_BLOCK // max(n * n, 1))
    for start in range(0, flat.shape[0], block):
        gaps = _inverse_gaps(flat[start : start + block])
        energy[start : start + block] = 0.5 * gaps.sum(axis=(-2, -1))
    return energy.reshape(u.shape[:-2])


def _retract(u: Array) -> Array:
    """Each row of u (N, 3) scaled back onto the unit sphere."""
    return np.asarray(u / np.linalg.norm(u, axis=1, keepdims=True), dtype=float)


def _tangential(v: Array, u: Array) -> Array:
    """v (N, 3) without its components along the unit vectors u (N, 3)."""
    return np.asarray(v - np.einsum("ij,ij->i", v, u)[:, None] * u, dtype=float)


def _energy_gradient(u: Array) -> tuple[float, Array]:
    """E(u) and its gradient on the sphere for unit vectors u (N, 3): the tangential part of
    ∂E/∂u_i = -Σ_j (u_i - u_j)/|u_i - u_j|³ (minus the Coulomb force between unit charges);
    u_i Σ_j 1/|u_i - u_j|³ is radial, so that is P_i Σ_j u_j/|u_i - u_j|³, P_i = I - u_i u_iᵀ."""
    inv = _inverse_gaps(u)
    inv3 = inv * inv
    inv3 *= inv
    return 0.5 * float(inv.sum()), _tangential(inv3 @ u, u)


#: Pairs (s, y, 1/sᵀy) of steps and gradient changes remembered by the L-BFGS direction.
Memory = list[tuple[Array, Array, float]]


def _lbfgs_direction(g: Array, memory: Memory, scale: float) -> Array:
    """-H g by the L-BFGS two-loop recursion over `memory`; H₀ is sᵀy/yᵀy of the latest
    pair, `scale` without one."""
    q = g.copy()
    alphas = []
    for s, y, rho in reversed(memory):
        a = rho * float(np.vdot(s, q))
        q -= a * y
        alphas.append(a)
    if memory:
        _, y, rho = memory[-1]
        scale = 1.0 / (rho * float(np.vdot(y, y)))
    q *= scale
    for (s, y, rho), a in zip(memory, reversed(alphas), strict=True):
        q += (a - rho * float(np.vdot(y, q))) * s
    return -q


def _descend(u: Array, tol: float) -> tuple[float, Array]:
    """A local minimum (E, u) of the Thomson energy from unit vectors u (N, 3): L-BFGS on
    the product of spheres (directions projected on the tangent planes, retraction by
    normalisation, Armijo backtracking), until no component of the gradient exceeds tol or
    no step lowers E any more (rounding)."""
    energy, g = _energy_gradient(u)
    memory: Memory = []
    first_step = _FIRST_STEP * math.sqrt(4.0 * math.pi / u.shape[0])
    for _ in range(_MAX_STEPS):
        g_max = float(np.abs(g).max())
        if g_max < tol:
            break
        d = _tangential(_lbfgs_direction(g, memory, first_step / g_max), u)
        slope = float(np.vdot(g, d))
        if slope >= 0.0:  # not a descent direction: forget and take a gradient step
            memory.clear()
            d = g * (-first_step / g_max)
            slope = float(np.vdot(g, d))
        t = 1.0
        while True:
            trial = _retract(u + t * d)
            trial_energy, trial_g = _energy_gradient(trial)
            if trial_energy <= energy + _ARMIJO * t * slope:
                break
            t *= 0.5
            if t < _MIN_STEP:
                return energy, u
        s, y = trial - u, trial_g - g
        sy = float(np.vdot(s, y))
        if sy > 0.0:
            memory.append((s, y, 1.0 / sy))
            del memory[:-_MEMORY]
        u, energy, g = trial, trial_energy, trial_g
    return energy, u


def _starts(n: int) -> list[Array]:
    """The descent's starting arrangements of n charges: the Fibonacci lattice, then
    _RANDOM_STARTS uniform ones from a generator seeded by n (the same in every process)."""
    rng = np.random.default_rng(n)
    random = [_retract(rng.normal(size=(n, 3))) for _ in range(_RANDOM_STARTS)]
    return [fibonacci_sphere(n), *random]


@functools.cache
def _arrangement(n: int) -> Array:
    """The lowest-energy arrangement found for n charges (read-only, see `thomson_points`):
    every start descended to _SCREEN_TOL, the lowest of them on to _FORCE_TOL."""
    if n < 0:
        raise ValueError(f"n: must be >= 0, got {n}")
    if n < 2 or n > THOMSON_RELAX_MAX:
        u = fibonacci_sphere(n)
    else:
        screened = min((_descend(s, _SCREEN_TOL) for s in _starts(n)), key=lambda found: found[0])
        u = _descend(screened[1], _FORCE_TOL)[1]
    u.flags.writeable = False
    return u


def thomson_points(n: int) -> Array:
    """(n, 3) unit vectors of n charges in the minimum-energy (Thomson) arrangement on the
    unit sphere: the lowest of the local minima the descent reaches from its starts (see
    `thomson_min_energy` for the accuracy); above THOMSON_RELAX_MAX the Fibonacci lattice.
    A new array each call; n < 0 is a ValueError."""
    return np.array(_arrangement(n))


@functools.cache
def thomson_min_energy(n: int) -> float | None:
    """E_min(N): the table for N ≤ 20; up to THOMSON_RELAX_MAX the energy of
    `thomson_points(n)`, rounded to 6 decimals like the table (the last bits of the descent
    may differ between machines' floating-point kernels, its 6th decimal does not); None
    for N = 0 and above THOMSON_RELAX_MAX.

    Accuracy measured for N = 21 … 100 against the lowest of 85 descents (the shipped 25
    and 60 more from other seeds): equal to 6 decimals except N = 78, a local minimum 2.8e-7
    above (relative); 21 (167.641622), 24, 32, 50, 72 and 100 (4448.350634) are the known
    minima. Cost of the first call (then cached), measured on 2 shared cores: 0.2 s for
    N = 21, 0.4 s for 72, 1 s for 100.
    """
    if n in THOMSON_MIN_ENERGY:
        return THOMSON_MIN_ENERGY[n]
    if n < 1 or n > THOMSON_RELAX_MAX:
        return None
    return round(float(thomson_energy(_arrangement(n), np.zeros(3))), 6)


@functools.cache
def thomson_spacing(n: int) -> float:
    """Smallest distance between n unit charges in the minimum-energy (Thomson) arrangement
    on the unit sphere: 2 for n = 2, √3 for 3, 1.633 (tetrahedron) for 4, √2 for 5 and 6,
    1.051 (icosahedron) for 12 (`thomson_points`); above THOMSON_RELAX_MAX a conservative
    estimate; inf for n < 2."""
    if n < 2:
        return math.inf
    if n > THOMSON_RELAX_MAX:
        return THOMSON_LARGE_FACTOR * math.sqrt(8.0 * math.pi / (math.sqrt(3.0) * n))
    return float(1.0 / _inverse_gaps(_arrangement(n)).max())


def thomson_ratio(p: Array, p_c: Array) -> Array | None:
    """E / E_min(N) for drones p (..., N, 3) around p_c (..., 3); None where E_min(N) is not
    known (N = 0, N > THOMSON_RELAX_MAX). N = 1 gives 1. The first call for an N above 20
    computes E_min(N) (`thomson_min_energy`, up to about 1 s), later ones reuse it."""
    n = int(np.asarray(p).shape[-2])
    e_min = thomson_min_energy(n)
    if e_min is None:
        return None
    energy = thomson_energy(p, p_c)
    if n < 2:
        return np.ones_like(energy)
    return np.asarray(energy / e_min, dtype=float)
