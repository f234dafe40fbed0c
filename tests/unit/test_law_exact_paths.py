"""The laws' cheaper evaluations equal the plain ones bit for bit: the centre step on
numbers against the vectorised centre command, saturation without a mask, the separation
stage's projection batched by width, and the neighbour search's shared offsets."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.strategies import SETTINGS, vec
from vehicle_link.laws.envelope import _project_halfspaces
from vehicle_link.laws.formation import saturate, saturation_scale
from vehicle_link.laws.guidance import GuidanceGains, centre_step, centre_velocity
from vehicle_link.laws.neighbours import DENSE_LIMIT, NeighbourSearch

GAINS = GuidanceGains(r_d=8.0, v0=2.0, k_a=1.5, max_speed=4.0, altitude=10.0)


@SETTINGS
@given(p_c=vec(3, 50.0), p_t=vec(2, 50.0), v_t=vec(2, 5.0), dt=st.floats(1e-3, 0.5))
def test_centre_step_equals_the_vectorised_centre_command(p_c, p_t, v_t, dt):
    """v_c, the central difference a_c along w = v_c - v_t and the Heun step, each from
    `centre_velocity` on arrays, are exactly what `centre_step` returns."""
    h = 1e-3
    step = centre_step(p_c, p_t, v_t, GAINS, dt, h)
    v_c = centre_velocity(p_c, p_t, v_t, GAINS)
    np.testing.assert_array_equal(step.v_c, v_c)
    w = v_c - np.append(v_t, 0.0)
    probes = np.array([p_c + h * w, p_c - h * w, p_c + dt * v_c])
    targets = np.array([p_t, p_t, p_t + dt * v_t])
    ahead, behind, k2 = centre_velocity(probes, targets, v_t, GAINS)
    np.testing.assert_array_equal(step.a_c, (ahead - behind) / (2.0 * h))
    np.testing.assert_array_equal(step.p_next, p_c + (0.5 * dt) * (v_c + k2))


def test_centre_step_on_the_target_points_east():
    """At r_t = 0 the numbers path takes the field's limit along +x, as the arrays do."""
    p_c = np.array([3.0, -1.0, 10.0])
    step = centre_step(p_c, p_c[:2], np.zeros(2), GAINS, 0.02)
    np.testing.assert_array_equal(step.v_c, centre_velocity(p_c, p_c[:2], np.zeros(2), GAINS))
    assert step.v_c[0] == pytest.approx(min(GAINS.k_a * GAINS.v0, GAINS.max_speed))


@SETTINGS
@given(v=vec((6, 3), 20.0), limit=st.floats(0.1, 10.0))
def test_saturate_scales_only_the_rows_beyond_the_limit(v, limit):
    out = saturate(v, limit)
    norm2 = (v * v).sum(axis=1)
    within = norm2 <= limit * limit
    np.testing.assert_array_equal(out[within], v[within])
    beyond = ~within
    np.testing.assert_array_equal(
        out[beyond], v[beyond] * (limit / np.sqrt(norm2[beyond]))[:, None]
    )


def test_saturation_scale_of_numbers_and_of_a_nan_norm():
    assert saturation_scale(4.0, 3.0) == 1.0
    assert saturation_scale(36.0, 3.0) == 0.5
    assert saturation_scale(float("nan"), 3.0) == 1.0
    nan_row = np.array([[np.nan, 1.0, 2.0]])
    np.testing.assert_array_equal(saturate(nan_row, 1.0), nan_row)


@pytest.mark.parametrize("seed", range(6))
def test_projection_of_a_row_does_not_depend_on_its_batch(seed: int) -> None:
    """Each row's nearest point is the same projected with rows of other widths (padded
    with bounds at +inf) as projected alone: the separation stage batches rows by width."""
    rng = np.random.default_rng(seed)
    rows, width = 12, 9
    e = rng.normal(size=(rows, width, 3))
    e /= np.linalg.norm(e, axis=-1, keepdims=True)
    b = rng.uniform(-0.5, 1.0, (rows, width))
    counts = rng.integers(1, width + 1, rows)
    for row, count in enumerate(counts):
        e[row, count:], b[row, count:] = 0.0, np.inf
    v0 = rng.normal(size=(rows, 3)) * 2.0
    batched = _project_halfspaces(v0, e, b)
    for row, count in enumerate(counts):
        alone = _project_halfspaces(
            v0[row : row + 1], e[row : row + 1, :count], b[row : row + 1, :count]
        )
        np.testing.assert_array_equal(batched[row], alone[0])


@pytest.mark.parametrize("n", (5, DENSE_LIMIT + 30))
def test_neighbour_search_shares_the_offsets_of_its_pairs(n: int) -> None:
    """`near` gives p_i - p_j and its squared norm for each pair, read-only, whether
    searched afresh or filtered from a wider search."""
    p = np.random.default_rng(n).uniform(-4.0, 4.0, (n, 3))
    search = NeighbourSearch(p)
    for radius in (5.0, 5.0, 3.0):
        pairs, offsets, gaps = search.near(radius)
        np.testing.assert_array_equal(offsets, p[pairs[:, 0]] - p[pairs[:, 1]])
        np.testing.assert_array_equal(gaps, np.einsum("ij,ij->i", offsets, offsets))
        assert np.all(gaps <= radius * radius)
        np.testing.assert_array_equal(pairs, search.pairs(radius))
    with pytest.raises(ValueError):
        search.near(5.0)[1][0, 0] = 0.0
