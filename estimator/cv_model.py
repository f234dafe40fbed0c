"""The constant-velocity (CV) target model and its Kalman-filter maths (SPEC §4): F, Q, H, R,
an observation's measurement (z, H, R), the predict and update steps (filterpy's pure
functions), the innovation, NIS and gate.

State x = [x, y, vx, vy]: position (m) and velocity (m/s) in the mission frame (local ENU,
x east, y north). Times in seconds. Process noise is continuous white noise acceleration
(CWNA) with power spectral density q (m²/s³) on each axis, independent between axes.

Derivation of Q. Per axis, with s = [p, v] and ds/dt = A s + G w, A = [[0, 1], [0, 0]],
G = [0, 1]ᵀ, E[w(t) w(τ)] = q δ(t - τ):

    F(dt) = exp(A dt) = [[1, dt], [0, 1]]
    Q(dt) = ∫₀^dt F(u) G q Gᵀ F(u)ᵀ du = q ∫₀^dt [[u², u], [u, 1]] du
          = q [[dt³/3, dt²/2], [dt²/2, dt]].

With the state ordered [x, y, vx, vy] both matrices are Kronecker products with I₂. The
CWNA Q composes exactly: F(a) Q(b) F(a)ᵀ + Q(a) = Q(a + b).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from filterpy import kalman
from numpy.typing import NDArray
from scipy.stats import chi2

from vehicle_link.bus.schema import Observation

Array = NDArray[np.float64]

DIM_X = 4
_I2 = np.eye(2)


def transition_matrix(dt: float) -> Array:
    """F(dt) (4, 4): x_k+1 = F x_k for the CV model, dt in s (may be negative)."""
    return np.array(
        [
            [1.0, 0.0, dt, 0.0],
            [0.0, 1.0, 0.0, dt],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def process_noise(dt: float, q: float) -> Array:
    """Q(dt) (4, 4) of CWNA with PSD q (m²/s³) over |dt| s: q [[dt³/3, dt²/2], [dt²/2, dt]] ⊗ I₂.

    A negative dt (retrodiction) uses |dt|, so Q stays positive semi-definite."""
    d = abs(dt)
    pp, pv, vv = q * d**3 / 3.0, q * d**2 / 2.0, q * d
    return np.array(
        [
            [pp, 0.0, pv, 0.0],
            [0.0, pp, 0.0, pv],
            [pv, 0.0, vv, 0.0],
            [0.0, pv, 0.0, vv],
        ]
    )


def measurement_matrix(with_velocity: bool) -> Array:
    """H: (2, 4) picking the position, or (4, 4) = I picking position and velocity."""
    return np.eye(DIM_X) if with_velocity else np.eye(2, DIM_X)


def measurement_noise(h_acc: float, vel_acc: float | None = None) -> Array:
    """R from reported 1-σ accuracies: h_acc² I₂ (m²), block-diagonal with vel_acc² I₂
    ((m/s)²) when a velocity is measured (vel_acc not None)."""
    if vel_acc is None:
        return np.asarray(h_acc**2 * _I2)
    return np.diag([h_acc**2, h_acc**2, vel_acc**2, vel_acc**2])


def measurement(obs: Observation) -> tuple[Array, Array, Array]:
    """A bus observation as the Kalman measurement z = H x + v, v ~ N(0, R): z its position
    p (m, mission frame), with its velocity v (m/s) when it has one (the record then holds
    its accuracy); H and R as `measurement_matrix` and `measurement_noise` give them from
    h_acc (m) and vel_acc (m/s). Pure."""
    if obs.v is None or obs.vel_acc is None:
        z, R = np.array(obs.p, dtype=float), measurement_noise(float(obs.h_acc))
    else:
        z = np.array([*obs.p, *obs.v], dtype=float)
        R = measurement_noise(float(obs.h_acc), float(obs.vel_acc))
    return z, measurement_matrix(len(z) == DIM_X), R


def predict(x: Array, P: Array, dt: float, q: float) -> tuple[Array, Array]:
    """CV prediction of x (4,), P (4, 4) over dt s: the prior F x and F P Fᵀ + Q, with
    F = transition_matrix(dt) and Q = process_noise(dt, q), q in m²/s³. Pure."""
    F, Q = transition_matrix(dt), process_noise(dt, q)
    x_prior: Array
    P_prior: Array
    x_prior, P_prior = kalman.predict(x, P, F, Q)
    return x_prior, P_prior


def innovation(x: Array, P: Array, z: Array, H: Array, R: Array) -> tuple[Array, Array]:
    """Innovation y = z - H x (m,) and its covariance S = H P Hᵀ + R (m, m)."""
    return z - H @ x, H @ P @ H.T + R


def update(x: Array, P: Array, z: Array, H: Array, R: Array) -> tuple[Array, Array]:
    """Kalman update of the prior x (4,), P (4, 4) by z (m,) = H x + v, v ~ N(0, R) (m, m/s):
    with y, S as in `innovation`, K = P Hᵀ S⁻¹, the posterior x + K y and P in Joseph form
    (I - K H) P (I - K H)ᵀ + K R Kᵀ. S must be invertible (gate with `nis` first). Pure."""
    x_post: Array
    P_post: Array
    x_post, P_post = kalman.update(x, P, z, R, H)
    return x_post, P_post


def nis(y: Array, S: Array) -> float:
    """Normalised innovation squared yᵀ S⁻¹ y (χ² with dim y degrees of freedom).

    A singular or non-finite S gives inf (the observation cannot be trusted)."""
    try:
        value = float(y @ np.linalg.solve(S, y))
    except np.linalg.LinAlgError:
        return math.inf
    return value if math.isfinite(value) else math.inf


@lru_cache(maxsize=64)
def gate_threshold(dim: int, probability: float) -> float:
    """χ² quantile for `dim` degrees of freedom: an innovation with NIS above it lies
    outside the gate holding `probability` of the correct observations."""
    return float(chi2.ppf(probability, dim))


def ellipse_axes(P_pos: Array) -> tuple[float, float, float]:
    """1-σ ellipse of a (2, 2) position covariance: (semi_major, semi_minor, orientation).

    Semi-axes in m; orientation (rad) of the major axis, counter-clockwise from east, in
    (-π/2, π/2]."""
    S = 0.5 * (P_pos + P_pos.T)
    w, V = np.linalg.eigh(S)
    w = np.maximum(w, 0.0)
    major = V[:, 1]
    angle = math.atan2(float(major[1]), float(major[0]))
    if angle <= -math.pi / 2:
        angle += math.pi
    elif angle > math.pi / 2:
        angle -= math.pi
    return math.sqrt(float(w[1])), math.sqrt(float(w[0])), angle
