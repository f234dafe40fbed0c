"""E_min(N) of the Thomson problem computed by the descent (`vehicle_link.laws.thomson`).

Checked against the published minima (N = 21 … 100), the table (N ≤ 20), the SPEC's
Coulomb law (the descent's gradient), itself in another process (determinism), and the
ratio E/E_min of relaxed, perturbed and random arrangements.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tests.strategies import SETTINGS
from vehicle_link.laws.formation import coulomb_repulsion
from vehicle_link.laws.thomson import (
    THOMSON_MIN_ENERGY,
    THOMSON_RELAX_MAX,
    _energy_gradient,
    fibonacci_sphere,
    thomson_energy,
    thomson_min_energy,
    thomson_points,
    thomson_ratio,
    thomson_spacing,
)

#: Known minimum energies for N > 20 (the published tables of the Thomson problem).
KNOWN = {
    21: 167.641622,
    24: 223.347074,
    32: 412.261275,
    50: 1055.182315,
    72: 2255.001191,
    100: 4448.350634,
}


def rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return np.asarray(q if np.linalg.det(q) > 0 else -q)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("n", sorted(KNOWN))
def test_min_energy_matches_the_known_minima(n: int) -> None:
    e_min = thomson_min_energy(n)
    assert e_min is not None
    assert abs(e_min - KNOWN[n]) <= 1e-5 * KNOWN[n], (n, e_min)


@pytest.mark.timeout(60)
def test_descent_reaches_the_tabulated_minima() -> None:
    """N ≤ 20 keep the table; the descent behind N > 20 reproduces it (to its 6 decimals)."""
    for n in range(2, 21):
        found = float(thomson_energy(thomson_points(n), np.zeros(3)))
        assert found == pytest.approx(THOMSON_MIN_ENERGY[n], abs=1e-6), n
        assert thomson_min_energy(n) == THOMSON_MIN_ENERGY[n]


def test_descent_gradient_is_minus_the_tangential_coulomb_force() -> None:
    u = fibonacci_sphere(30)
    energy, g = _energy_gradient(u)
    force = coulomb_repulsion(u, 1.0)
    force -= np.sum(force * u, axis=1, keepdims=True) * u
    np.testing.assert_allclose(g, -force, rtol=0, atol=1e-12 * np.abs(force).max())
    assert energy == pytest.approx(float(thomson_energy(u, np.zeros(3))), rel=1e-14)


@pytest.mark.timeout(120)
def test_min_energy_is_the_same_in_another_process() -> None:
    """Replayed metrics equal live ones: E_min(N) and the arrangement to the last bit."""
    n = 37  # a hard case: the lowest minimum is reached from about 1 random start in 5
    code = (
        "from vehicle_link.laws.thomson import thomson_min_energy, thomson_points;"
        f"print(repr(thomson_min_energy({n})), thomson_points({n}).tobytes().hex())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=100, check=True
    )
    e_min, points = out.stdout.split()
    assert e_min == repr(thomson_min_energy(n))
    assert points == thomson_points(n).tobytes().hex()


def test_min_energy_is_cached() -> None:
    thomson_min_energy(30)
    hits = thomson_min_energy.cache_info().hits
    assert thomson_min_energy(30) == thomson_min_energy(30)
    assert thomson_min_energy.cache_info().hits == hits + 2


@pytest.mark.timeout(60)
@pytest.mark.parametrize("n", [30, 100])
def test_ratio_of_the_relaxed_arrangement_is_one(n: int) -> None:
    """Turned, scaled and moved over three samples (T, N, 3): ratio 1 at each."""
    centres = np.array([[0.0, 0.0, 0.0], [120.0, -40.0, 30.0], [-5.0, 7.0, 2.0]])
    p = np.stack(
        [
            c + r * thomson_points(n) @ rotation(k).T
            for k, (c, r) in enumerate(zip(centres, (1.0, 7.5, 0.3), strict=True))
        ]
    )
    ratio = thomson_ratio(p, centres)
    assert ratio is not None and ratio.shape == (3,)
    np.testing.assert_allclose(ratio, 1.0, atol=1e-9)


#: E_min(N) is rounded to 6 decimals: an arrangement may sit up to 5e-7 below it, relative
#: to E_min(40) ≈ 660 under 1e-9.
ROUNDING = 1e-9


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1))
def test_ratio_of_random_arrangements_is_at_least_one(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(40, 3)) * rng.uniform(0.1, 50.0, (40, 1))
    ratio = thomson_ratio(p, np.zeros(3))
    assert ratio is not None and ratio >= 1.0


@SETTINGS
@given(
    shift=hnp.arrays(np.float64, (40, 3), elements=st.floats(-0.02, 0.02)),
    radius=st.floats(0.1, 100.0),
)
def test_ratio_near_the_minimum_is_at_least_one(shift: np.ndarray, radius: float) -> None:
    """E_min(40) is a minimum: no small move of its arrangement lowers E below it."""
    p = radius * (thomson_points(40) + shift)
    ratio = thomson_ratio(p, np.zeros(3))
    assert ratio is not None and ratio >= 1.0 - ROUNDING


def test_above_the_limit_there_is_no_ratio() -> None:
    n = THOMSON_RELAX_MAX + 1
    assert thomson_min_energy(n) is None and thomson_min_energy(0) is None
    assert thomson_ratio(fibonacci_sphere(n), np.zeros(3)) is None
    np.testing.assert_array_equal(thomson_points(n), fibonacci_sphere(n))
    assert 0.0 < thomson_spacing(n) < thomson_spacing(THOMSON_RELAX_MAX)


def test_points_are_unit_vectors_and_a_fresh_copy() -> None:
    u = thomson_points(24)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-15)
    u[:] = 0.0
    assert np.linalg.norm(thomson_points(24), axis=1).min() == pytest.approx(1.0)
    assert thomson_spacing(24) == pytest.approx(
        min(
            math.dist(a, b)
            for i, a in enumerate(thomson_points(24))
            for b in thomson_points(24)[i + 1 :]
        )
    )
    with pytest.raises(ValueError, match=r"^n: must be >= 0, got -1$"):
        thomson_points(-1)


def test_batched_energy_spanning_several_blocks_equals_each_sample() -> None:
    """250 drones: 64 samples a block, so 70 samples take two blocks."""
    rng = np.random.default_rng(3)
    p = rng.normal(size=(70, 250, 3))
    centres = rng.normal(size=(70, 3))
    each = [float(thomson_energy(p[k], centres[k])) for k in range(70)]
    np.testing.assert_allclose(thomson_energy(p, centres), each, rtol=1e-14)
