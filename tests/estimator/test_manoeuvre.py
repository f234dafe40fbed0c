"""The manoeuvre-tolerant option (two-model IMM) on a target that drives straight, then
turns: it should track nearly as well as a quiet CV filter on the straight part and nearly
as well as a manoeuvring CV filter in the turn, and notice the turn."""

from __future__ import annotations

import numpy as np

from estimator import ManoeuvreModel, TrackerConfig
from tests.estimator.truth import MonteCarlo, manoeuvre_truth, monte_carlo

TRUTH = manoeuvre_truth(speed=3.0, omega=0.4, t_turn=4.0)  # 1.2 m/s² in the turn
Q_QUIET, Q_MANOEUVRE = 0.02, 3.0  # m²/s³


def run(cfg: TrackerConfig) -> tuple[MonteCarlo, MonteCarlo]:
    """(straight part 1.5-4 s, turn 4.5-8 s) of 12 runs with three drones."""
    mc = monte_carlo(TRUTH, (1.0, 1.5, 2.0), cfg, runs=12, duration=8.0, seed=11)
    return mc.between(1.5, 4.0), mc.between(4.5, 8.0)


def test_imm_combines_the_best_of_both_models():
    quiet = run(TrackerConfig(q=Q_QUIET))
    agile = run(TrackerConfig(q=Q_MANOEUVRE))
    model = ManoeuvreModel(q_manoeuvre=Q_MANOEUVRE, sojourn_quiet=10.0, sojourn_manoeuvre=5.0)
    imm = run(TrackerConfig(q=Q_QUIET, manoeuvre=model))
    straight = [part[0].rmse for part in (quiet, agile, imm)]
    turn = [part[1].rmse for part in (quiet, agile, imm)]
    assert straight[2] < 1.15 * straight[0] and straight[2] < 0.85 * straight[1], straight
    assert turn[2] < 0.6 * turn[0] and turn[2] < 1.15 * turn[1], turn
    p_straight, p_turn = (float(np.mean(part.p_manoeuvre)) for part in imm)
    assert p_turn > 2.0 * p_straight, (p_straight, p_turn)
    assert np.all(np.isnan(quiet[0].p_manoeuvre))  # no IMM, no mode probability
