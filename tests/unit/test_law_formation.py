"""Unit and property tests of the virtual-structure and behaviour laws (SPEC §3).

Sphere attraction, Coulomb repulsion (exact and cut-off), saturation and the Thomson
energy, each checked against independent computations written here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tests.strategies import SETTINGS, coord
from vehicle_link.laws.formation import (
    CENTRE_ESCAPE,
    MIN_PAIR_DISTANCE,
    THOMSON_MIN_ENERGY,
    FormationGains,
    coulomb_repulsion,
    coulomb_repulsion_cutoff,
    saturate,
    sphere_attraction,
    thomson_energy,
    thomson_ratio,
)
from vehicle_link.laws.thomson import THOMSON_RELAX_MAX


def points(n_min: int = 1, n_max: int = 8, bound: float = 1e3) -> st.SearchStrategy[np.ndarray]:
    return st.integers(n_min, n_max).flatmap(
        lambda n: hnp.arrays(np.float64, (n, 3), elements=coord(bound))
    )


gain = st.floats(0.01, 10.0)


def min_pair_distance(p: np.ndarray) -> float:
    n = len(p)
    if n < 2:
        return math.inf
    return min(math.dist(p[i], p[j]) for i in range(n) for j in range(i + 1, n))


def repulsion_reference(p: np.ndarray, k_r: float, r_cut: float = math.inf) -> np.ndarray:
    """Plain double loop of SPEC §3's Coulomb sum (pairs closer than r_cut only)."""
    n = len(p)
    out = np.zeros((n, 3))
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            d = [p[i][c] - p[j][c] for c in range(3)]
            r = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
            if r >= r_cut:
                continue
            for c in range(3):
                out[i][c] += k_r * d[c] / r**3
    return out


def repulsion_scale(p: np.ndarray, k_r: float) -> np.ndarray:
    """Σ_m k_r / |p_n - p_m|^2 per drone: the size of the summed terms, for tolerances."""
    d = p[:, None, :] - p[None, :, :]
    r2 = np.einsum("ijk,ijk->ij", d, d)
    np.fill_diagonal(r2, np.inf)
    return np.sum(k_r / np.maximum(r2, MIN_PAIR_DISTANCE**2), axis=1)


def unit_vectors(n: int) -> st.SearchStrategy[np.ndarray]:
    """n unit vectors in R^3 (normalised bounded vectors, norm kept away from 0)."""
    raw = hnp.arrays(np.float64, (n, 3), elements=st.floats(-1.0, 1.0))
    return raw.filter(lambda a: bool(np.all(np.linalg.norm(a, axis=1) > 1e-3))).map(
        lambda a: a / np.linalg.norm(a, axis=1, keepdims=True)
    )


def random_rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


# --------------------------------------------------------------------------- sphere attraction


@SETTINGS
@given(p=points(), p_c=hnp.arrays(np.float64, 3, elements=coord()), r_a=gain, k_s=gain)
def test_sphere_attraction_matches_formula(p, p_c, r_a, k_s):
    out = sphere_attraction(p, p_c, r_a, k_s)
    assert out.shape == p.shape
    for n in range(len(p)):
        d = [p[n][c] - p_c[c] for c in range(3)]
        r2 = d[0] ** 2 + d[1] ** 2 + d[2] ** 2
        if r2 == 0.0:
            continue  # the documented escape, tested separately
        expected = [-k_s * d[c] * (r2 - r_a**2) for c in range(3)]
        scale = k_s * math.sqrt(r2) * (r2 + r_a**2)
        np.testing.assert_allclose(out[n], expected, rtol=1e-9, atol=1e-12 * scale)


@SETTINGS
@given(u=unit_vectors(6), p_c=hnp.arrays(np.float64, 3, elements=coord()), r_a=gain, k_s=gain)
def test_sphere_attraction_zero_on_sphere(u, p_c, r_a, k_s):
    p = p_c + r_a * u
    out = sphere_attraction(p, p_c, r_a, k_s)
    # only the rounding of p itself remains: |F| ~ k_s r_a * 2 r_a * |δp|
    tol = k_s * r_a * (2 * r_a + 1.0) * 1e-12 * (np.max(np.abs(p)) + 1.0)
    assert np.all(np.linalg.norm(out, axis=1) <= tol)


@SETTINGS
@given(
    u=unit_vectors(5),
    factor=st.floats(1e-3, 10.0).filter(lambda f: abs(f - 1.0) > 1e-3),
    p_c=hnp.arrays(np.float64, 3, elements=coord(100.0)),
    r_a=gain,
    k_s=gain,
)
def test_sphere_attraction_inward_outside_outward_inside(u, factor, p_c, r_a, k_s):
    d = factor * r_a * u
    out = sphere_attraction(p_c + d, p_c, r_a, k_s)
    radial = np.einsum("ij,ij->i", out, u)
    if factor > 1.0:
        assert np.all(radial < 0.0)
    else:
        assert np.all(radial > 0.0)
    # and the force is purely radial
    tangential = out - radial[:, None] * u
    assert np.all(np.linalg.norm(tangential, axis=1) <= 1e-9 * (np.abs(radial) + 1e-300))


@pytest.mark.parametrize("r_a, k_s", [(2.0, 5.0), (0.5, 0.1), (10.0, 3.0)])
def test_sphere_attraction_centre_escape(r_a, k_s):
    """A drone exactly at the centre is pushed up (+z) with magnitude k_s r_a^3 CENTRE_ESCAPE."""
    p_c = np.array([3.0, -4.0, 10.0])
    p = np.array([p_c, p_c + np.array([r_a, 0.0, 0.0]), p_c])
    out = sphere_attraction(p, p_c, r_a, k_s)
    assert np.all(np.isfinite(out))
    for n in (0, 2):
        assert out[n, 0] == 0.0
        assert out[n, 1] == 0.0
        assert out[n, 2] > 0.0
        assert out[n, 2] == pytest.approx(k_s * r_a**3 * CENTRE_ESCAPE)
    assert np.allclose(out[1], 0.0)
    # per-drone centres (N, 3) follow the same convention
    out2 = sphere_attraction(p, np.broadcast_to(p_c, p.shape), r_a, k_s)
    np.testing.assert_array_equal(out, out2)


# --------------------------------------------------------------------------- Coulomb repulsion


@SETTINGS
@given(p=points(1, 8), k_r=gain)
def test_repulsion_matches_double_loop(p, k_r):
    assume(min_pair_distance(p) > 1e-2)
    out = coulomb_repulsion(p, k_r)
    ref = repulsion_reference(p, k_r)
    scale = repulsion_scale(p, k_r)
    assert out.shape == p.shape
    assert np.all(np.abs(out - ref) <= 1e-9 * scale[:, None] + 1e-300)


@SETTINGS
@given(p=points(2, 10), k_r=gain)
def test_repulsion_antisymmetric(p, k_r):
    """Σ_n F_r(n) = 0 for any cloud, coincident and near pairs included."""
    out = coulomb_repulsion(p, k_r)
    assert np.all(np.isfinite(out))
    total = np.abs(out.sum(axis=0))
    assert np.all(total <= 1e-9 * np.sum(np.abs(out), axis=0) + 1e-12)


@SETTINGS
@given(a=hnp.arrays(np.float64, 3, elements=coord()), b=hnp.arrays(np.float64, 3, elements=coord()))
def test_repulsion_newton_third_law_pair(a, b):
    out = coulomb_repulsion(np.array([a, b]), 0.7)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[0], -out[1])
    d = a - b
    r = np.linalg.norm(d)
    if r >= MIN_PAIR_DISTANCE:
        np.testing.assert_allclose(out[0], 0.7 * d / r**3, rtol=1e-9)


def test_repulsion_coincident_pair_finite_and_opposite():
    p = np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    out = coulomb_repulsion(p, 5.0)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[0], -out[1])
    # lower index along -x, higher along +x, with the floored magnitude
    np.testing.assert_allclose(out[0], [-5.0 / MIN_PAIR_DISTANCE**2, 0.0, 0.0])
    np.testing.assert_allclose(out[1], [5.0 / MIN_PAIR_DISTANCE**2, 0.0, 0.0])


def test_repulsion_three_coincident_and_near_pairs_are_finite():
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1e-5, 0.0, 0.0]])
    out = coulomb_repulsion(p, 2.0)
    assert np.all(np.isfinite(out))
    assert np.allclose(out.sum(axis=0), 0.0, atol=1e-6 * np.abs(out).sum())
    assert np.all(np.linalg.norm(out, axis=1) <= 3 * 2.0 / MIN_PAIR_DISTANCE**2 * (1 + 1e-12))


def test_repulsion_near_pair_floored_magnitude_along_offset():
    """A pair closer than MIN_PAIR_DISTANCE gets magnitude k_r / MIN^2 along its offset."""
    d = np.array([3e-4, -4e-4, 0.0])  # |d| = 5e-4 < MIN_PAIR_DISTANCE
    out = coulomb_repulsion(np.array([d, [0.0, 0.0, 0.0]]), 1.5)
    expected = 1.5 / MIN_PAIR_DISTANCE**2 * d / np.linalg.norm(d)
    np.testing.assert_allclose(out[0], expected, rtol=1e-12)
    np.testing.assert_allclose(out[1], -expected, rtol=1e-12)


def test_repulsion_single_drone_is_zero():
    np.testing.assert_array_equal(coulomb_repulsion(np.array([[1.0, 2.0, 3.0]]), 1.0), 0.0)
    np.testing.assert_array_equal(coulomb_repulsion_cutoff(np.zeros((1, 3)), 1.0, 2.0), 0.0)


@SETTINGS
@given(p=points(1, 10, bound=50.0), k_r=gain, extra=st.floats(1.01, 10.0))
def test_cutoff_equals_exact_beyond_max_distance(p, k_r, extra):
    d = p[:, None, :] - p[None, :, :]
    r_max = float(np.max(np.linalg.norm(d, axis=-1)))
    exact = coulomb_repulsion(p, k_r)
    cut = coulomb_repulsion_cutoff(p, k_r, extra * r_max + 1e-6)
    scale = repulsion_scale(p, k_r)
    assert np.all(np.abs(exact - cut) <= 1e-9 * scale[:, None] + 1e-300)


@SETTINGS
@given(p=points(2, 12, bound=20.0), k_r=gain, r_cut=st.floats(0.5, 30.0))
def test_cutoff_error_bound_and_reference(p, k_r, r_cut):
    """|F - F_cut|(n) <= k_r N_far(n) / r_cut^2, and F_cut is the sum over pairs < r_cut."""
    dist = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    assume(not np.any(np.abs(dist - r_cut) < 1e-9 * r_cut))  # no pair on the boundary
    exact = coulomb_repulsion(p, k_r)
    cut = coulomb_repulsion_cutoff(p, k_r, r_cut)
    assert np.all(np.isfinite(cut))
    n_far = np.sum(dist >= r_cut, axis=1)  # the diagonal is 0 < r_cut
    scale = repulsion_scale(p, k_r)
    err = np.linalg.norm(exact - cut, axis=1)
    assert np.all(err <= k_r * n_far / r_cut**2 + 1e-9 * scale)
    if min_pair_distance(p) > 1e-2:
        ref = repulsion_reference(p, k_r, r_cut)
        assert np.all(np.abs(cut - ref) <= 1e-9 * scale[:, None] + 1e-300)
    assert np.all(np.abs(cut.sum(axis=0)) <= 1e-9 * np.sum(np.abs(cut), axis=0) + 1e-12)


def test_cutoff_coincident_pair_matches_exact():
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [100.0, 0.0, 0.0]])
    exact = coulomb_repulsion(p[:3], 1.0)
    cut = coulomb_repulsion_cutoff(p, 1.0, 10.0)
    assert np.all(np.isfinite(cut))
    np.testing.assert_allclose(cut[:3], exact, rtol=1e-12)
    np.testing.assert_array_equal(cut[3], 0.0)


# --------------------------------------------------------------------------- saturate


@SETTINGS
@given(
    v=st.integers(2, 3).flatmap(
        lambda dim: hnp.arrays(
            np.float64, st.tuples(st.integers(1, 8), st.just(dim)), elements=coord(1e4)
        )
    ),
    limit=st.floats(1e-3, 100.0),
)
def test_saturate(v, limit):
    out = saturate(v, limit)
    norm_in = np.linalg.norm(v, axis=1)
    norm_out = np.linalg.norm(out, axis=1)
    assert out.shape == v.shape
    assert np.all(norm_out <= limit * (1 + 1e-12))
    small = norm_in <= limit
    np.testing.assert_array_equal(out[small], v[small])  # untouched, bit for bit
    big = ~small
    np.testing.assert_allclose(norm_out[big], limit, rtol=1e-12)
    # direction preserved: out = s v with 0 < s <= 1
    for n in np.nonzero(big)[0]:
        s = norm_out[n] / norm_in[n]
        np.testing.assert_allclose(out[n], s * v[n], rtol=1e-12, atol=1e-15 * limit)
        assert np.dot(out[n], v[n]) > 0


def test_saturate_zero_stays_zero():
    out = saturate(np.zeros((3, 3)), 2.0)
    np.testing.assert_array_equal(out, 0.0)
    out = saturate(np.array([[0.0, 0.0], [3.0, 4.0]]), 1.0)
    np.testing.assert_array_equal(out[0], 0.0)
    np.testing.assert_allclose(out[1], [0.6, 0.8])


# --------------------------------------------------------------------------- Thomson


def tetrahedron() -> np.ndarray:
    return np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float) / math.sqrt(3)


def octahedron() -> np.ndarray:
    return np.vstack([np.eye(3), -np.eye(3)])


@pytest.mark.parametrize("shape", [tetrahedron, octahedron])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_thomson_ratio_regular_polyhedra(shape, seed):
    rng = np.random.default_rng(seed)
    p_c = rng.uniform(-100, 100, 3)
    radius = rng.uniform(0.5, 20)
    p = p_c + radius * shape() @ random_rotation(seed).T
    assert thomson_ratio(p, p_c) == pytest.approx(1.0, abs=1e-6)


def test_thomson_energy_double_loop():
    rng = np.random.default_rng(7)
    for n in range(2, 13):
        p = rng.normal(size=(n, 3)) * rng.uniform(0.1, 5.0, (n, 1))
        u = [row / np.linalg.norm(row) for row in p]
        ref = sum(1.0 / np.linalg.norm(u[i] - u[j]) for i in range(n) for j in range(i + 1, n))
        assert thomson_energy(p + 3.0, np.full(3, 3.0)) == pytest.approx(ref, rel=1e-9)


def test_thomson_ratio_edge_cases():
    assert thomson_ratio(np.zeros((1, 3)), np.zeros(3)) == 1.0
    assert thomson_ratio(np.zeros((0, 3)), np.zeros(3)) is None
    # 21 coincident drones: every gap floored at 1e-3, E_min(21) computed (not tabulated)
    assert thomson_ratio(np.ones((21, 3)), np.zeros(3)) == pytest.approx(210e3 / 167.641622)
    assert thomson_ratio(np.ones((THOMSON_RELAX_MAX + 1, 3)), np.zeros(3)) is None
    # a drone at the centre counts as +z
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    assert thomson_energy(p, np.zeros(3)) == pytest.approx(0.5)


@SETTINGS
@given(
    u=st.integers(2, 12).flatmap(unit_vectors),
    radii=hnp.arrays(np.float64, 12, elements=st.floats(0.1, 100.0)),
    p_c=hnp.arrays(np.float64, 3, elements=coord(100.0)),
)
def test_thomson_ratio_at_least_one(u, radii, p_c):
    p = p_c + u * radii[: len(u), None]
    ratio = thomson_ratio(p, p_c)
    assert ratio is not None
    assert ratio >= 1.0 - 1e-6


def _pair_energy(u: np.ndarray) -> np.ndarray:
    n = u.shape[1]
    iu, ju = np.triu_indices(n, 1)
    return np.sum(1.0 / np.linalg.norm(u[:, iu] - u[:, ju], axis=-1), axis=1)


def _thomson_minimum(n: int, restarts: int = 6, iters: int = 3000, seed: int = 0) -> float:
    """Projected gradient descent of Σ 1/|u_i - u_j| on the unit sphere, batched restarts."""
    rng = np.random.default_rng(seed + n)
    u = rng.normal(size=(restarts, n, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    eye = np.eye(n, dtype=bool)
    step = 0.5 / n
    for _ in range(iters):
        d = u[:, :, None, :] - u[:, None, :, :]
        r = np.linalg.norm(d, axis=-1)
        r[:, eye] = np.inf
        force = np.sum(d / r[..., None] ** 3, axis=2)  # -grad E
        force -= np.sum(force * u, axis=-1, keepdims=True) * u  # tangent projection
        u = u + step * force
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return float(np.min(_pair_energy(u)))


@pytest.mark.timeout(30)
def test_thomson_min_energy_table_by_minimisation():
    """Slow-ish (~3 s): the tabulated E_min(N), N = 2..12, are real minima (to 1e-4)."""
    for n in range(2, 13):
        found = _thomson_minimum(n)
        assert found == pytest.approx(THOMSON_MIN_ENERGY[n], abs=1e-4), n


# --------------------------------------------------------------------------- gains


@pytest.mark.parametrize(
    "kwargs",
    [
        {"r_a": 0.0, "k_s": 1.0, "k_r": 1.0, "saturation": 1.0},
        {"r_a": 1.0, "k_s": -1.0, "k_r": 1.0, "saturation": 1.0},
        {"r_a": 1.0, "k_s": 1.0, "k_r": -1.0, "saturation": 1.0},
        {"r_a": 1.0, "k_s": 1.0, "k_r": 1.0, "saturation": math.inf},
        {"r_a": 1.0, "k_s": 1.0, "k_r": 1.0, "saturation": 1.0, "r_cut": 0.0},
        {"r_a": math.nan, "k_s": 1.0, "k_r": 1.0, "saturation": 1.0},
    ],
)
def test_formation_gains_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        FormationGains(**kwargs)


def test_formation_gains_accepts_zero_repulsion():
    assert FormationGains(r_a=2.0, k_s=5.0, k_r=0.0, saturation=3.0).k_r == 0.0
