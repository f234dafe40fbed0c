"""The IMM of CV models: the mode chain, the mixture moments, predict and update (against
filterpy's IMMEstimator)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import IMMEstimator, KalmanFilter

from estimator.cv_model import (
    measurement_matrix,
    measurement_noise,
    process_noise,
    transition_matrix,
)
from estimator.imm import combine, imm_predict, imm_update, markov_matrix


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


@pytest.mark.parametrize("with_velocity", [False, True])
def test_imm_update_matches_filterpy(with_velocity):
    """The pure IMM update equals IMMEstimator.update per model and in the posterior mode
    probabilities."""
    rng = np.random.default_rng(5)
    xs = rng.normal(size=(2, 4))
    A = rng.normal(size=(2, 4, 4))
    Ps = A @ A.transpose(0, 2, 1) + np.eye(4)
    mu, qs, sojourn, dt = np.array([0.6, 0.4]), (0.05, 3.0), (20.0, 5.0), 0.3
    H = measurement_matrix(with_velocity)
    R = measurement_noise(0.8, 0.3 if with_velocity else None)
    z = rng.normal(size=len(H))
    filters = []
    for x, P, q in zip(xs, Ps, qs, strict=True):
        f = KalmanFilter(dim_x=4, dim_z=len(H))
        f.x, f.P = x.reshape(4, 1).copy(), P.copy()
        f.F, f.Q, f.H, f.R = transition_matrix(dt), process_noise(dt, q), H, R
        filters.append(f)
    imm = IMMEstimator(filters, mu, markov_matrix(dt, sojourn))
    imm.predict()
    imm.update(z.reshape(-1, 1))
    pxs, pPs, c = imm_predict(xs, Ps, mu, dt, qs, sojourn)
    uxs, uPs, umu = imm_update(pxs, pPs, c, z, H, R)
    for f, x, P in zip(filters, uxs, uPs, strict=True):
        np.testing.assert_allclose(f.x.ravel(), x, atol=1e-12)
        np.testing.assert_allclose(f.P, P, atol=1e-12)
    np.testing.assert_allclose(umu, imm.mu, atol=1e-12)
