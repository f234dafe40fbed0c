"""Interacting multiple model (IMM) of CV models: mode chain, mixing, predict and update.

Model j is the CV model of `estimator.cv_model` with its own PSD q_j (m²/s³): xs (n, 4) and
Ps (n, 4, 4) hold the models' states [x, y, vx, vy] (m, m/s, mission frame) and covariances,
mu (n,) the mode probabilities. Times in seconds.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

import numpy as np
from filterpy.stats import logpdf

from estimator.cv_model import Array, innovation, predict, update


def markov_matrix(dt: float, sojourn: Sequence[float]) -> Array:
    """Mode transition matrix M[i, j] = P(mode j at t + dt | mode i at t) for modes with mean
    sojourn times `sojourn` (s): mode i is left with probability 1 - exp(-dt/τ_i), evenly
    towards the other modes."""
    n = len(sojourn)
    leave = 1.0 - np.exp(-abs(dt) / np.asarray(sojourn, dtype=float))
    M = np.repeat((leave / (n - 1))[:, None], n, axis=1)
    np.fill_diagonal(M, 1.0 - leave)
    return np.asarray(M)


def combine(xs: Array, Ps: Array, w: Array) -> tuple[Array, Array]:
    """Moment-matched Gaussian of a mixture: x = Σ w_i x_i, P = Σ w_i (P_i + (x_i - x)(x_i - x)ᵀ).

    xs: (n, 4), Ps: (n, 4, 4), w: (n,) weights summing to 1."""
    x = w @ xs
    d = xs - x
    return x, np.einsum("i,ijk->jk", w, Ps + d[:, :, None] * d[:, None, :])


def imm_predict(
    xs: Array, Ps: Array, mu: Array, dt: float, qs: Sequence[float], sojourn: Sequence[float]
) -> tuple[Array, Array, Array]:
    """IMM prediction of CV models with PSDs qs over dt s. Pure.

    Mixing: c_j = Σ_i M_ij μ_i, ω_ij = M_ij μ_i / c_j, then each model j is predicted from
    its mixed initial condition (x0_j, P0_j) = combine(xs, Ps, ω[:, j]).
    Returns the predicted xs (n, 4), Ps (n, 4, 4) and mode probabilities c (n,)."""
    M = markov_matrix(dt, sojourn)
    c = mu @ M
    omega = M * mu[:, None] / c[None, :]
    out_x, out_P = np.empty_like(xs), np.empty_like(Ps)
    for j, q in enumerate(qs):
        x0, P0 = combine(xs, Ps, omega[:, j])
        out_x[j], out_P[j] = predict(x0, P0, dt, q)
    return out_x, out_P, c


def imm_update(
    xs: Array, Ps: Array, c: Array, z: Array, H: Array, R: Array
) -> tuple[Array, Array, Array]:
    """IMM update of the models' priors xs (n, 4), Ps (n, 4, 4) by z (m,) = H x + v,
    v ~ N(0, R). Pure.

    Each model j gets its Kalman update; the mode probabilities are μ_j = c_j Λ_j / Σ_i c_i Λ_i
    from the predicted c (n,) and the likelihoods Λ_j = N(y_j; 0, S_j) of the models'
    innovations, an underflowed Λ_j taken as the smallest normal float (as filterpy's
    KalmanFilter does). Returns the posterior xs, Ps and μ (n,)."""
    out_x, out_P = np.empty_like(xs), np.empty_like(Ps)
    likelihood = np.empty(len(c))
    for j, (x, P) in enumerate(zip(xs, Ps, strict=True)):
        y, S = innovation(x, P, z, H, R)
        likelihood[j] = math.exp(logpdf(y, cov=S)) or sys.float_info.min
        out_x[j], out_P[j] = update(x, P, z, H, R)
    mu = c * likelihood
    return out_x, out_P, mu / mu.sum()
