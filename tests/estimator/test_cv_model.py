"""The CV model's maths: F, the CWNA Q (against its defining integral), H, R, the predict and
update steps, NIS, gate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import quad_vec
from scipy.stats import chi2

from estimator.cv_model import (
    ellipse_axes,
    gate_threshold,
    innovation,
    measurement_matrix,
    measurement_noise,
    nis,
    predict,
    process_noise,
    transition_matrix,
    update,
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


@pytest.mark.parametrize("with_velocity", [False, True])
def test_update_is_the_information_form(with_velocity):
    """The Joseph-form update equals the information form P⁺ = (P⁻¹ + Hᵀ R⁻¹ H)⁻¹,
    x⁺ = P⁺ (P⁻¹ x + Hᵀ R⁻¹ z)."""
    rng = np.random.default_rng(7)
    A = rng.normal(size=(4, 4))
    x, P = rng.normal(size=4), A @ A.T + np.eye(4)
    H = measurement_matrix(with_velocity)
    R = measurement_noise(1.5, 0.4 if with_velocity else None)
    z = H @ x + rng.normal(size=len(H))
    x_post, P_post = update(x, P, z, H, R)
    Ri = np.linalg.inv(R)
    P_info = np.linalg.inv(np.linalg.inv(P) + H.T @ Ri @ H)
    np.testing.assert_allclose(P_post, P_info, atol=1e-12)
    np.testing.assert_allclose(x_post, P_info @ (np.linalg.solve(P, x) + H.T @ Ri @ z), atol=1e-12)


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
