"""The whole-swarm laws' fast paths (blocked Coulomb sums, shared neighbour search, the
separation stage's shortcuts and k-d tree search, the avoidance shortcut) equal plain
evaluations of the same laws, written out here pair by pair, on random swarms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vehicle_link.laws.avoidance import (
    AvoidanceParams,
    Obstacles,
    avoidance_velocity,
    in_band,
    obstacle_ellipse,
    obstacle_offsets,
    obstacle_radius,
    time_to_contact,
)
from vehicle_link.laws.envelope import Clip, Envelope, _project_halfspaces, apply_envelope
from vehicle_link.laws.formation import (
    MIN_PAIR_DISTANCE,
    coulomb_repulsion,
    coulomb_repulsion_cutoff,
)
from vehicle_link.laws.neighbours import DENSE_LIMIT, NeighbourSearch

#: Swarm sizes on both sides of the dense limit and of the repulsion's row blocks.
SIZES = (2, 5, 40, DENSE_LIMIT, DENSE_LIMIT + 1, 150, 400)
TOLERANCE = 1e-9  # m/s, the separation stage's own


def _swarm(rng: np.random.Generator, n: int, moving: bool) -> tuple[np.ndarray, ...]:
    """Positions (N, 3) m spread to about 2 m apart, with a coincident and a nearly
    coincident pair; setpoints v and velocities u (N, 3) m/s: a formation flying together
    (a common velocity, small differences) or a disordered one."""
    p = rng.uniform(-1.0, 1.0, (n, 3)) * max(2.0, 1.2 * n ** (1 / 3)) + [0.0, 0.0, 30.0]
    if n > 3:
        p[1] = p[0]
        p[3] = p[2] + 1e-4
    spread = 0.3 if moving else 3.0
    common = rng.normal(size=3) * 2.0
    v = common + rng.normal(size=(n, 3)) * spread
    u = common + rng.normal(size=(n, 3)) * spread
    return p, v, u


def _separated_row(
    p: np.ndarray, v: np.ndarray, u: np.ndarray, n: int, env: Envelope
) -> np.ndarray:
    """Drone n's setpoint after the separation stage, by its definition: a bound from every
    other drone, those that can bind kept (b < |v_n| + |w|), and, where a hold meets them
    all, only those a velocity within |v_n| of v_n can exceed; then the nearest point."""
    others = np.delete(np.arange(len(p)), n)
    d = p[others] - p[n]
    r = np.linalg.norm(d, axis=1)
    split = np.where(n < others, 1.0, -1.0)[:, None] * np.array([1.0, 0.0, 0.0])
    e = np.where(r[:, None] > 0, d / np.where(r > 0, r, 1.0)[:, None], split)
    w = 0.5 * (u[n] + u[others])
    b = np.maximum(r - env.min_separation, 0.0) / (2.0 * env.horizon) + np.sum(w * e, axis=1)
    speed = np.linalg.norm(v[n])
    binding = b < speed + np.linalg.norm(w, axis=1)
    e, b = e[binding], b[binding]
    if not np.any(e @ v[n] - b > TOLERANCE):
        return v[n]
    if np.all(b >= 0.0):
        reached = e @ v[n] + speed >= b - TOLERANCE
        e, b = e[reached], b[reached]
    return _project_halfspaces(v[n][None], e[None], b[None])[0]


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("moving", [True, False])
@pytest.mark.parametrize("at_rest", [False, True])
def test_separation_equals_its_definition_row_by_row(n: int, moving: bool, at_rest: bool) -> None:
    """Candidate search (all pairs, or a k-d tree in two steps), the shortcut for swarms
    that cannot close too fast, the filters and the packing into rows change nothing."""
    rng = np.random.default_rng(1000 * n + 10 * moving + at_rest)
    p, v, u = _swarm(rng, n, moving)
    env = Envelope(1e6, 1e6, -1e6, 1e6, min_separation=float(rng.uniform(0.3, 1.5)))
    out = apply_envelope(p, v, env, None if at_rest else u)
    u_used = np.zeros_like(u) if at_rest else u
    expected = np.array([_separated_row(p, v, u_used, k, env) for k in range(n)])
    np.testing.assert_allclose(out.v, expected, rtol=0, atol=TOLERANCE)
    np.testing.assert_array_equal(out.clipped[:, Clip.SEPARATION], np.any(expected != v, axis=1))


def test_separation_of_a_settled_formation_is_left_as_it_is() -> None:
    """Drones flying together far apart for their speeds: nothing to separate, also when
    the k-d tree path finds no pair near enough (the quick exit of a large swarm)."""
    g = np.arange(12.0) * 4.0
    p = np.stack(np.meshgrid(g, g, g[:5]), axis=-1).reshape(-1, 3) + np.array([0.0, 0.0, 20.0])
    v = np.tile([1.5, -0.5, 0.0], (len(p), 1))
    out = apply_envelope(p, v, Envelope(20.0, 5.0, 0.0, 100.0, min_separation=1.0), v + 0.01)
    np.testing.assert_array_equal(out.v, v)
    assert not out.clipped.any()


def _repulsion_reference(p: np.ndarray, k_r: float, r_cut: float = math.inf) -> np.ndarray:
    """SPEC §3's Coulomb sum over the other drones (closer than or at r_cut), with the
    floor of MIN_PAIR_DISTANCE and the index-order split of coincident drones."""
    force = np.zeros_like(p)
    for n in range(len(p)):
        others = np.delete(np.arange(len(p)), n)
        d = p[n] - p[others]
        r = np.linalg.norm(d, axis=1)
        near = r <= r_cut
        d, r, others = d[near], r[near], others[near]
        coincident = r == 0
        d[coincident] = np.where(n < others[coincident], -1.0, 1.0)[:, None] * [
            MIN_PAIR_DISTANCE,
            0.0,
            0.0,
        ]
        r = np.where(coincident, MIN_PAIR_DISTANCE, r)
        force[n] = np.sum(k_r * d / (np.maximum(r, MIN_PAIR_DISTANCE) ** 2 * r)[:, None], axis=0)
    return force


@pytest.mark.parametrize("n", (1, *SIZES))
def test_repulsion_blocks_and_cutoff_equal_the_sum_over_pairs(n: int) -> None:
    """The exact sum in blocks of rows (each pair once, Newton's third law) and the
    cut-off's sum over the shared neighbour search, to 1e-9 of the largest term."""
    rng = np.random.default_rng(n)
    p, _, _ = _swarm(rng, n, moving=True)
    k_r, r_cut = 2.0, 3.0
    scale = 1e-9 * k_r / MIN_PAIR_DISTANCE**2
    np.testing.assert_allclose(coulomb_repulsion(p, k_r), _repulsion_reference(p, k_r), atol=scale)
    search = NeighbourSearch(p)
    search.pairs(2.0 * r_cut)  # a wider query first: the cut-off filters its pairs
    cut = coulomb_repulsion_cutoff(p, k_r, r_cut, search)
    np.testing.assert_allclose(cut, _repulsion_reference(p, k_r, r_cut), atol=scale)


@pytest.mark.parametrize("n", SIZES)
def test_neighbour_search_reuses_its_widest_query(n: int) -> None:
    """Pairs within a radius are the same whether searched afresh or filtered from a wider
    search, and equal the pairs of the distance matrix."""
    p, _, _ = _swarm(np.random.default_rng(n), n, moving=True)
    gaps = np.linalg.norm(p[:, None] - p[None], axis=-1)
    search = NeighbourSearch(p)
    for radius in (6.0, 2.5, 4.0, 0.5):
        i, j = np.nonzero(np.triu(gaps <= radius, k=1))
        got = search.pairs(radius)
        assert sorted(map(tuple, got.tolist())) == list(zip(i.tolist(), j.tolist(), strict=True))


def test_avoidance_steers_exactly_the_drones_its_rule_activates() -> None:
    """With no turn state, a drone is steered for an obstacle when it is in the band,
    outside the ellipse and reaches it within the lookahead; others keep their velocity
    (the quick exit for drones beyond reach included)."""
    rng = np.random.default_rng(5)
    params = AvoidanceParams()
    for _ in range(300):
        k = int(rng.integers(1, 3))
        obstacles = Obstacles(rng.uniform(-10, 10, (k, 3)), rng.uniform(0.5, 3.0, (k, 3)))
        p = rng.uniform(-25.0, 25.0, (6, 3))
        v = rng.normal(size=(6, 3)) * rng.uniform(0.1, 6.0)
        out, turn = avoidance_velocity(p, v, obstacles, params, np.zeros((6, k), np.int8))
        ab = obstacle_ellipse(obstacles.half_extents, params.margin)[None]
        tau = time_to_contact(obstacle_offsets(p, obstacles), v[:, None, :2], ab)
        outside = obstacle_radius(p, obstacles, params.margin) > 1.0
        active = in_band(p, obstacles, params.margin) & outside & (tau <= params.lookahead)
        np.testing.assert_array_equal(turn != 0, active)
        inside = in_band(p, obstacles, params.margin) & ~outside
        untouched = ~(active | inside).any(axis=1)
        np.testing.assert_array_equal(out[untouched], v[untouched])


@pytest.mark.parametrize("seed", range(4))
def test_separation_near_its_shortcut_threshold(seed: int) -> None:
    """Well-spaced swarms flying together, with separations from none to the nearest
    pair's gap: the stage acts on some, and is left out on others only where it would not
    act (small swarms: every pair at once; large ones: the k-d tree's first search)."""
    rng = np.random.default_rng(seed)
    for n in (12, 3 * DENSE_LIMIT):
        g = np.arange(math.ceil(n ** (1 / 3))) * 3.0
        grid = np.stack(np.meshgrid(g, g, g), axis=-1).reshape(-1, 3)[:n]
        acted = 0
        for _ in range(25):
            p = grid + rng.uniform(-0.5, 0.5, grid.shape) + [0.0, 0.0, 30.0]
            v = rng.normal(size=3) + rng.normal(size=(n, 3)) * 0.4
            u = v + rng.normal(size=(n, 3)) * 0.4
            env = Envelope(1e6, 1e6, -1e6, 1e6, min_separation=float(rng.uniform(0.0, 2.0)))
            out = apply_envelope(p, v, env, u)
            expected = np.array([_separated_row(p, v, u, k, env) for k in range(n)])
            np.testing.assert_allclose(out.v, expected, rtol=0, atol=TOLERANCE)
            acted += bool(out.clipped[:, Clip.SEPARATION].any())
        assert 0 < acted < 25  # both sides of the threshold were seen


@pytest.mark.parametrize("n", (2, 10, 3 * DENSE_LIMIT))
@pytest.mark.parametrize("margin", (-1e-3, 1e-3))
def test_separation_of_a_head_on_pair_at_its_closing_limit(n: int, margin: float) -> None:
    """Two drones flying at each other at 2 m/s, the others at rest far away: braked when
    the closing limit of their gap is just below 2 m/s, untouched just above (the bound of
    the swarm's closing speeds is tight here)."""
    env = Envelope(1e6, 1e6, -1e6, 1e6, min_separation=1.0)
    gap = env.min_separation + 2.0 * env.horizon * 2.0 * (1.0 + margin)
    p = np.zeros((n, 3))
    p[:, 0] = np.arange(n) * 50.0
    p[1, 0] = gap
    v = np.zeros((n, 3))
    v[0, 0], v[1, 0] = 2.0, -2.0
    out = apply_envelope(p, v, env, np.zeros((n, 3)))
    expected = np.array([_separated_row(p, v, np.zeros((n, 3)), k, env) for k in range(n)])
    np.testing.assert_allclose(out.v, expected, rtol=0, atol=TOLERANCE)
    assert out.clipped[:2, Clip.SEPARATION].all() == (margin < 0)
