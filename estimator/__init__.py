"""Multi-drone target tracking: Kalman fusion of the drones' camera observations (SPEC §4).

`cv_model` holds the constant-velocity maths (F, Q, H, R, NIS, gate), `datatypes` the
observations, estimates, verdicts and config, `tracker` the stateful `TargetTracker`.
Mission frame (local ENU, m, m/s), ground-station clock (s).
"""

from estimator.datatypes import (
    AdaptiveNoise,
    Estimate,
    Observation,
    ObserverCounts,
    Outcome,
    Reject,
    TrackerConfig,
    TrackStatus,
    Verdict,
)
from estimator.tracker import MALFORMED_OBSERVER, TargetTracker

__all__ = [
    "MALFORMED_OBSERVER",
    "AdaptiveNoise",
    "Estimate",
    "Observation",
    "ObserverCounts",
    "Outcome",
    "Reject",
    "TargetTracker",
    "TrackStatus",
    "TrackerConfig",
    "Verdict",
]
