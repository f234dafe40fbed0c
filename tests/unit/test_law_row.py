"""The row-restricted laws an agent evaluates equal its row of the whole-swarm evaluation."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.strategies import SETTINGS, vec
from vehicle_link.laws.avoidance import AvoidanceParams, Obstacles
from vehicle_link.laws.command_law import LawSet, velocity_command, velocity_command_row
from vehicle_link.laws.envelope import Envelope
from vehicle_link.laws.formation import (
    MIN_PAIR_DISTANCE,
    FormationGains,
    coulomb_repulsion,
    coulomb_repulsion_cutoff,
    coulomb_repulsion_row,
)
from vehicle_link.laws.neighbours import DENSE_LIMIT

TOL = 1e-9
#: Commands pass the envelope's fence projection, whose two evaluation orders (one row, all
#: rows) were seen to differ by 1.5e-9 m/s near a polygon corner: agree to 1e-8 m/s.
TOL_COMMAND = 1e-8


@st.composite
def swarms(draw: st.DrawFn, max_n: int = 24) -> np.ndarray:
    """(N, 3) positions in ±15 m, some of them copies of others (coincident drones) or
    nudged copies (pairs closer than the separation and the repulsion floor)."""
    n = draw(st.integers(1, max_n))
    p = draw(vec((n, 3), 15.0))
    for _ in range(draw(st.integers(0, min(n - 1, 3)))):
        i, j = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        p[i] = p[j] + draw(st.sampled_from([0.0, 1e-4, 0.3]))
    return p


@st.composite
def law_sets(draw: st.DrawFn) -> LawSet:
    k = draw(st.integers(0, 3))
    centres = draw(vec((k, 3), 15.0))
    half = np.abs(draw(vec((k, 3), 4.0))) + 0.5
    fence = draw(st.sampled_from(["none", "disc", "polygon", "both"]))
    polygon = np.array([[-12.0, -10.0], [14.0, -9.0], [11.0, 13.0], [-10.0, 8.0]])
    envelope = Envelope(
        max_speed_h=draw(st.floats(0.5, 12.0)),
        max_speed_v=draw(st.floats(0.5, 5.0)),
        altitude_floor=draw(st.floats(-5.0, 3.0)),
        altitude_ceiling=draw(st.floats(4.0, 20.0)),
        min_separation=draw(st.sampled_from([0.0, 0.5, 2.0, 6.0])),
        fence_radius=12.0 if fence in ("disc", "both") else None,
        fence_polygon=polygon if fence in ("polygon", "both") else None,
    )
    gains = FormationGains(
        r_a=draw(st.floats(0.5, 6.0)),
        k_s=draw(st.floats(0.1, 6.0)),
        k_r=draw(st.floats(0.0, 6.0)),
        saturation=draw(st.floats(0.5, 6.0)),
        r_cut=draw(st.sampled_from([None, 1.0, 5.0, 40.0])),
    )
    return LawSet(gains, AvoidanceParams(), Obstacles(centres, half), envelope)


@given(swarms(max_n=DENSE_LIMIT + 16), st.floats(0.0, 6.0), st.sampled_from([None, 0.5, 4.0]))
@SETTINGS
def test_repulsion_row_equals_its_row_of_the_full_sum(
    p: np.ndarray, k_r: float, r_cut: float | None
) -> None:
    """To 1e-9 relative to the largest pair term, k_r / max(gap, MIN_PAIR_DISTANCE)^2 (the
    two sums add the same terms in a different order)."""
    full = coulomb_repulsion(p, k_r) if r_cut is None else coulomb_repulsion_cutoff(p, k_r, r_cut)
    gaps = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.diag(np.full(len(p), np.inf))
    largest = k_r / max(float(gaps.min(initial=np.inf)), MIN_PAIR_DISTANCE) ** 2
    for n in range(len(p)):
        row = coulomb_repulsion_row(p, n, k_r, r_cut)
        np.testing.assert_allclose(row, full[n : n + 1], rtol=0, atol=TOL * max(1.0, largest))


@given(
    swarms(),
    law_sets(),
    vec(3, 15.0),
    vec(3, 6.0),
    vec(3, 2.0),
    st.data(),
)
@SETTINGS
def test_velocity_command_row_equals_row_n_of_the_swarm_command(
    p: np.ndarray,
    laws: LawSet,
    p_c: np.ndarray,
    v_c: np.ndarray,
    a_c: np.ndarray,
    data: st.DataObject,
) -> None:
    n_drones, k = len(p), len(laws.obstacles)
    u = data.draw(vec((n_drones, 3), 6.0))  # the drones' current velocities
    sphere = np.array(data.draw(st.lists(st.booleans(), min_size=n_drones, max_size=n_drones)))
    turn = np.array(
        data.draw(
            st.lists(st.sampled_from([-1, 0, 1]), min_size=n_drones * k, max_size=n_drones * k)
        ),
        dtype=np.int8,
    ).reshape(n_drones, k)
    full = velocity_command(p, p_c, v_c, sphere, laws, turn, a_c, u)
    for n in range(n_drones):
        row = velocity_command_row(p, n, p_c, v_c, bool(sphere[n]), laws, turn[n : n + 1], a_c, u)
        np.testing.assert_allclose(
            row.v_formation, full.v_formation[n : n + 1], rtol=0, atol=TOL_COMMAND
        )
        np.testing.assert_allclose(row.v, full.v[n : n + 1], rtol=0, atol=TOL_COMMAND)
        np.testing.assert_allclose(row.a, full.a[n : n + 1], rtol=0, atol=TOL_COMMAND)
        np.testing.assert_array_equal(row.turn, full.turn[n : n + 1])
        np.testing.assert_array_equal(row.clipped, full.clipped[n : n + 1])


def test_row_of_a_large_swarm_uses_the_same_neighbour_set_as_the_k_d_tree() -> None:
    """Beyond DENSE_LIMIT the swarm evaluation pairs drones with a k-d tree; the row's
    direct search finds the same close neighbours (separation and cut-off)."""
    rng = np.random.default_rng(3)
    p = rng.uniform(-6.0, 6.0, size=(3 * DENSE_LIMIT, 3)) + np.array([0.0, 0.0, 10.0])
    envelope = Envelope(5.0, 2.0, 2.0, 30.0, min_separation=1.5)
    laws = LawSet(
        FormationGains(4.0, 1.0, 2.0, 3.0, r_cut=3.0), AvoidanceParams(), Obstacles.none(), envelope
    )
    sphere = np.ones(len(p), dtype=bool)
    turn = np.zeros((len(p), 0), dtype=np.int8)
    args = (np.array([0.0, 0.0, 10.0]), np.array([1.0, 0.0, 0.0]))
    full = velocity_command(p, *args, sphere, laws, turn)
    assert full.clipped[:, 1].sum() > 10  # separation acted on many drones
    for n in range(len(p)):
        row = velocity_command_row(p, n, *args, True, laws, turn[n : n + 1])
        np.testing.assert_allclose(row.v, full.v[n : n + 1], rtol=0, atol=TOL_COMMAND)
