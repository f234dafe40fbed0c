"""Statistical tests of the fused estimate on simulated data with known truth (SPEC §4):
NEES consistency over Monte-Carlo runs and RMSE against the number of observers.

The seeds are fixed, so the tests are deterministic; the negative controls show the NEES
test rejects a mis-specified filter.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from estimator import TrackerConfig
from tests.estimator.truth import MonteCarlo, cv_truth, monte_carlo, turn_truth

RUNS = 30
DURATION = 8.0  # s
TRANSIENT = 2.0  # s ignored after initialisation (velocity starts unknown)
SIGMAS = (1.0, 1.5, 2.0)  # three drones with different, known noise (m, 1-σ per axis)


def nees_bounds(runs: int, dof: int = 4, p: float = 0.95) -> tuple[float, float]:
    """Two-sided p bounds of the average of `runs` independent χ²(dof) NEES values."""
    lo, hi = chi2.ppf([(1 - p) / 2, (1 + p) / 2], dof * runs) / runs
    return float(lo), float(hi)


def nees_summary(mc: MonteCarlo) -> tuple[float, float]:
    """(time mean of the K-run average NEES, fraction of steps whose K-run average lies
    inside the 95 % bounds)."""
    lo, hi = nees_bounds(mc.nees.shape[0])
    avg = mc.nees.mean(axis=0)
    return float(avg.mean()), float(np.mean((avg >= lo) & (avg <= hi)))


def test_bounds_are_the_chi2_average_bounds():
    lo, hi = nees_bounds(30)
    assert lo == pytest.approx(3.052, abs=1e-3)
    assert hi == pytest.approx(5.074, abs=1e-3)


@pytest.mark.parametrize(
    "name, truth, q",
    [
        # a CWNA target with the filter's own q (m²/s³)
        ("constant velocity", cv_truth(0.05, (0.0, 0.0, 2.0, -2.0)), 0.05),
        # a 3 m/s target turning at 0.2 rad/s (0.6 m/s² centripetal), q matched to it
        ("turning", turn_truth(3.0, 0.2), 0.2),
    ],
    ids=["constant-velocity", "turning"],
)
def test_filter_is_consistent(name, truth, q):
    mc = monte_carlo(truth, SIGMAS, TrackerConfig(q=q), RUNS, DURATION, seed=1).after(TRANSIENT)
    lo, hi = nees_bounds(RUNS)
    mean, inside = nees_summary(mc)
    assert lo <= mean <= hi, f"{name}: average NEES {mean:.3f} outside [{lo:.3f}, {hi:.3f}]"
    assert inside >= 0.8, f"{name}: only {inside:.0%} of the steps inside the bounds"


@pytest.mark.parametrize(
    "name, truth, q, reported",
    [
        # the drones claim twice their real accuracy: over-confident
        ("optimistic h_acc", cv_truth(0.05, (0.0, 0.0, 2.0, -2.0)), 0.05, (0.5, 0.75, 1.0)),
        # the filter's q is ten times too small for the turn
        ("q too small", turn_truth(3.0, 0.2), 0.02, None),
    ],
    ids=["optimistic-h_acc", "q-too-small"],
)
def test_nees_detects_a_mis_specified_filter(name, truth, q, reported):
    cfg = TrackerConfig(q=q)
    mc = monte_carlo(truth, SIGMAS, cfg, RUNS, DURATION, seed=1, reported=reported)
    mean, _ = nees_summary(mc.after(TRANSIENT))
    assert mean > nees_bounds(RUNS)[1], f"{name}: NEES {mean:.3f} not flagged"


def rmse_by_observers(max_n: int = 5) -> np.ndarray:
    """Position RMSE (m) after the transient for 1..max_n drones of 2 m noise each, tracking
    a 2.8 m/s straight-line target (the same seed for every n)."""
    truth = turn_truth(2.8, 1e-9)  # a straight line, to 1e-8 m
    cfg = TrackerConfig(q=0.02)
    return np.array(
        [
            monte_carlo(truth, [2.0] * n, cfg, runs=16, duration=6.0, seed=7).after(2.0).rmse
            for n in range(1, max_n + 1)
        ]
    )


def test_rmse_decreases_like_one_over_sqrt_n():
    rmse = rmse_by_observers()
    n = np.arange(1, len(rmse) + 1)
    assert np.all(np.diff(rmse) < 0), f"RMSE not strictly decreasing: {rmse}"
    ratio = rmse * np.sqrt(n) / rmse[0]  # 1 for an exact 1/sqrt(n) law
    assert np.all((ratio > 0.8) & (ratio < 1.25)), f"RMSE·sqrt(n)/RMSE(1) = {ratio}"
    slope = np.polyfit(np.log(n), np.log(rmse), 1)[0]
    assert -0.6 < slope < -0.4, f"log-log slope {slope:.3f}"
