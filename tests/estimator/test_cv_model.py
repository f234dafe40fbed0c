"""The CV model's maths: F, the CWNA Q (against its defining integral), H, R, NIS, gate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import IMMEstimator, KalmanFilter
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import quad_vec
from scipy.stats import chi2

from estimator.cv_model import (
    combine,
    ellipse_axes,
    gate_threshold,
    imm_predict,
    innovation,
    markov_matrix,
    measurement_matrix,
    measurement_noise,
    nis,
    predict,
    process_noise,
    transition_matrix,
)
from tests.strategies import SETTINGS

dt_st = st.floats(0.0, 10.0)
q_st = st.floats(1e-4, 10.0)


@pytest.mark.parametrize("dt, q", [(0.1, 0.5), (1.0, 2.0), (3.7, 0.01)])
def test_q_is_the_cwna_integral(dt, q):
    """Q(dt) = ∫₀^dt F(u) G q Gᵀ F(u)ᵀ du with G mapping white acceleration to velocity."""
    G = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    integral, _ = quad_vec(lambda u: transition_matrix(u) @ G @ G.T @ transition_matrix(u).T, 0, dt)
    np.testing.assert_allclose(process_noise(dt, q), q * integral, rtol=1e-10, atol=1e-14)


def test_q_per_axis_blocks():
    Q = process_noise(2.0, 3.0)
    for axis in (0, 1):
        block = Q[np.ix_([axis, axis + 2], [axis, axis + 2])]
        np.testing.assert_allclose(block, 3.0 * np.array([[8 / 3, 2.0], [2.0, 2.0]]))
    assert Q[0, 1] == Q[0, 3] == Q[2, 3] == 0.0  # axes independent


@SETTINGS
@given(a=dt_st, b=dt_st, q=q_st)
def test_f_and_q_compose(a, b, q):
    """Predicting over a then b equals predicting over a + b (exact for CWNA)."""
    Fa, Fb = transition_matrix(a), transition_matrix(b)
    np.testing.assert_allclose(Fb @ Fa, transition_matrix(a + b), atol=1e-12)
    composed = Fb @ process_noise(a, q) @ Fb.T + process_noise(b, q)
    scale = max(1.0, float(np.abs(process_noise(a + b, q)).max()))
    np.testing.assert_allclose(composed, process_noise(a + b, q), atol=1e-9 * scale)


@SETTINGS
@given(dt=st.floats(-10.0, 10.0), q=q_st)
def test_q_is_symmetric_psd(dt, q):
    Q = process_noise(dt, q)
    np.testing.assert_array_equal(Q, Q.T)
    assert np.linalg.eigvalsh(Q).min() >= -1e-12 * max(1.0, float(np.abs(Q).max()))


def test_predict_moves_at_constant_velocity():
    x, P = predict(np.array([1.0, 2.0, 3.0, -4.0]), np.eye(4), 0.5, 0.0)
    np.testing.assert_allclose(x, [2.5, 0.0, 3.0, -4.0])
    np.testing.assert_allclose(P[0, 0], 1.0 + 0.25)  # var(x) + dt² var(vx)


def test_measurement_matrices_and_noise():
    np.testing.assert_array_equal(measurement_matrix(False), [[1, 0, 0, 0], [0, 1, 0, 0]])
    np.testing.assert_array_equal(measurement_matrix(True), np.eye(4))
    np.testing.assert_array_equal(measurement_noise(2.0), 4.0 * np.eye(2))
    np.testing.assert_array_equal(measurement_noise(2.0, 0.5), np.diag([4, 4, 0.25, 0.25]))


def test_nis_and_gate():
    x, P = np.zeros(4), np.diag([3.0, 3.0, 1.0, 1.0])
    H, R = measurement_matrix(False), measurement_noise(1.0)
    y, S = innovation(x, P, np.array([2.0, -4.0]), H, R)
    np.testing.assert_array_equal(y, [2.0, -4.0])
    np.testing.assert_array_equal(S, 4.0 * np.eye(2))
    assert nis(y, S) == pytest.approx((4 + 16) / 4)
    assert nis(y, np.zeros((2, 2))) == math.inf  # singular S: never inside a gate
    assert gate_threshold(2, 0.9973) == pytest.approx(chi2.ppf(0.9973, 2))
    assert gate_threshold(2, 0.9973) == pytest.approx(11.829, abs=1e-3)
    assert gate_threshold(4, 0.99) == pytest.approx(13.277, abs=1e-3)


@pytest.mark.parametrize("angle", [0.0, 0.3, 1.2, -0.7, math.pi / 2])
def test_ellipse_axes(angle):
    c, s = math.cos(angle), math.sin(angle)
    V = np.array([[c, -s], [s, c]])
    P = V @ np.diag([9.0, 1.0]) @ V.T
    major, minor, orientation = ellipse_axes(P)
    assert (major, minor) == pytest.approx((3.0, 1.0))
    assert orientation == pytest.approx(angle, abs=1e-9)


def test_markov_matrix():
    M = markov_matrix(2.0, (20.0, 5.0))
    np.testing.assert_allclose(M.sum(axis=1), 1.0)
    assert M[0, 1] == pytest.approx(1 - math.exp(-0.1))
    assert M[1, 0] == pytest.approx(1 - math.exp(-0.4))
    np.testing.assert_array_equal(markov_matrix(0.0, (20.0, 5.0)), np.eye(2))


def test_combine_is_the_mixture_moments():
    xs = np.array([[0.0, 0.0, 1.0, 0.0], [2.0, 0.0, 1.0, 0.0]])
    Ps = np.stack([np.eye(4), 3 * np.eye(4)])
    x, P = combine(xs, Ps, np.array([0.5, 0.5]))
    np.testing.assert_allclose(x, [1.0, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(P, np.diag([2.0 + 1.0, 2.0, 2.0, 2.0]))


@pytest.mark.parametrize("dt", [0.0, 0.1, 1.5])
def test_imm_predict_matches_filterpy(dt):
    """The pure IMM prediction (used between observations) equals IMMEstimator.predict per
    model and in the predicted mode probabilities. (IMMEstimator's own combined prior
    weights the models by the previous μ, not the predicted c̄; the tracker combines with
    c̄, as in the textbook.)"""
    rng = np.random.default_rng(4)
    xs = rng.normal(size=(2, 4))
    A = rng.normal(size=(2, 4, 4))
    Ps = A @ A.transpose(0, 2, 1) + np.eye(4)
    mu, qs, sojourn = np.array([0.7, 0.3]), (0.05, 3.0), (20.0, 5.0)
    filters = []
    for x, P, q in zip(xs, Ps, qs, strict=True):
        f = KalmanFilter(dim_x=4, dim_z=2)
        f.x, f.P = x.reshape(4, 1).copy(), P.copy()
        f.F, f.Q = transition_matrix(dt), process_noise(dt, q)
        filters.append(f)
    imm = IMMEstimator(filters, mu, markov_matrix(dt, sojourn))
    imm.predict()
    pxs, pPs, c = imm_predict(xs, Ps, mu, dt, qs, sojourn)
    for f, x, P in zip(filters, pxs, pPs, strict=True):
        np.testing.assert_allclose(f.x.ravel(), x, atol=1e-12)
        np.testing.assert_allclose(f.P, P, atol=1e-12)
    np.testing.assert_allclose(c, imm.cbar, atol=1e-15)
