"""Simulated targets with known truth and noisy drone observations for the tracker tests.

Mission frame (ENU, m, m/s), seconds. Drone d of n observes at rate Hz with phase d/(n rate).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from estimator import TargetTracker, TrackerConfig
from estimator.cv_model import process_noise, transition_matrix
from vehicle_link.bus.schema import Observation

Truth = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def schedule(n: int, duration: float, rate: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Observation times (s) and drone indices (vehicle id - 1) of n staggered drones, in
    time order."""
    k = np.arange(round(duration * rate))
    times = (k[:, None] / rate + np.arange(n)[None, :] / (rate * n)).ravel()
    return times, np.tile(np.arange(n), len(k))


def cv_truth(q: float, x0: Sequence[float]) -> Truth:
    """A CWNA target (PSD q, m²/s³) from x0 at t = 0, sampled exactly at the given times."""

    def make(times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        states = np.empty((len(times), 4))
        x, t_prev = np.asarray(x0, dtype=float), 0.0
        for i, t in enumerate(times):
            dt = t - t_prev
            if dt > 0:
                w = np.linalg.cholesky(process_noise(dt, q)) @ rng.standard_normal(4)
                x = transition_matrix(dt) @ x + w
            states[i], t_prev = x, t
        return states

    return make


def turn_truth(speed: float, omega: float) -> Truth:
    """A target on a circle from the origin, heading east at `speed` m/s, turning left at
    omega rad/s (centripetal acceleration speed·omega)."""

    def make(times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        th = omega * times
        r = speed / omega
        return np.stack(
            [r * np.sin(th), r * (1 - np.cos(th)), speed * np.cos(th), speed * np.sin(th)], 1
        )

    return make


@dataclass(frozen=True)
class MonteCarlo:
    """Per run (K) and per observation step: NEES (4 dof), squared position error (m²) and
    IMM manoeuvre probability (NaN without IMM) after each observation; `times` (s)."""

    times: np.ndarray
    nees: np.ndarray
    err2: np.ndarray
    p_manoeuvre: np.ndarray

    def between(self, t0: float, t1: float = np.inf) -> MonteCarlo:
        m = (self.times >= t0) & (self.times < t1)
        return MonteCarlo(self.times[m], self.nees[:, m], self.err2[:, m], self.p_manoeuvre[:, m])

    def after(self, t0: float) -> MonteCarlo:
        return self.between(t0)

    @property
    def rmse(self) -> float:
        return float(np.sqrt(self.err2.mean()))


def monte_carlo(
    truth: Truth,
    sigmas: Sequence[float],
    config: TrackerConfig,
    runs: int,
    duration: float,
    seed: int,
    reported: Sequence[float] | None = None,
) -> MonteCarlo:
    """Run `runs` independent trials: drone d's noise is sigmas[d] (m, 1-σ per axis); it
    reports h_acc = reported[d] (default: the true sigma)."""
    times, who = schedule(len(sigmas), duration)
    sig = np.asarray(sigmas, dtype=float)[who]
    rep = np.asarray(reported if reported is not None else sigmas, dtype=float)[who]
    nees = np.empty((runs, len(times)))
    err2 = np.empty((runs, len(times)))
    p_man = np.empty((runs, len(times)))
    for k in range(runs):
        rng = np.random.default_rng(seed + k)
        states = truth(times, rng)
        z = states[:, :2] + sig[:, None] * rng.standard_normal((len(times), 2))
        tracker = TargetTracker(config)
        for i, t in enumerate(times):
            p = (float(z[i, 0]), float(z[i, 1]))
            tracker.submit(Observation(int(who[i]) + 1, float(t), i, p, float(rep[i])))
            est = tracker.estimate_at(float(t))
            dx = est.state - states[i]
            nees[k, i] = dx @ np.linalg.solve(est.covariance, dx)
            err2[k, i] = dx[0] ** 2 + dx[1] ** 2
            p_man[k, i] = est.p_manoeuvre
    return MonteCarlo(times, nees, err2, p_man)


def manoeuvre_truth(speed: float, omega: float, t_turn: float) -> Truth:
    """Straight east at `speed` m/s from the origin until t_turn s, then a left turn at
    omega rad/s."""

    def make(times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        s = np.maximum(times - t_turn, 0.0)
        th = omega * s
        r = speed / omega
        x = speed * np.minimum(times, t_turn) + r * np.sin(th)
        y = r * (1 - np.cos(th))
        return np.stack([x, y, speed * np.cos(th), speed * np.sin(th)], 1)

    return make
