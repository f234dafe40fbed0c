"""Multi-drone target tracking: Kalman fusion of the drones' camera observations (SPEC §4).

`cv_model` holds the constant-velocity maths (F, Q, H, R, NIS, gate; the IMM mixing),
`datatypes` the observations, estimates, verdicts and config, `tracker` the stateful
`TargetTracker` (sequential fusion, late-arrival re-filtering, track life cycle).
Mission frame (local ENU, m, m/s), ground-station clock (s).

    tracker = TargetTracker(TrackerConfig(q=0.5))
    verdict = tracker.submit(Observation(observer=2, t=t, x=x, y=y, h_acc=1.5), now=clock())
    estimate = tracker.estimate_at(clock())   # e.g. at 10 Hz; estimate.usable, .as_dict()
"""

from estimator.datatypes import (
    Estimate,
    ManoeuvreModel,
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
    "Estimate",
    "ManoeuvreModel",
    "Observation",
    "ObserverCounts",
    "Outcome",
    "Reject",
    "TargetTracker",
    "TrackStatus",
    "TrackerConfig",
    "Verdict",
]
