"""Multi-drone target tracking: Kalman fusion of the drones' camera observations (SPEC §4).

`cv_model` holds the constant-velocity Kalman maths (F, Q, H, R, predict, update, NIS, gate),
`imm` the interacting multiple model of CV models (mode chain, mixing, predict, update),
`datatypes` the estimates, verdicts and config, `tracker` the stateful `TargetTracker`
(sequential fusion, late-arrival re-filtering, track life cycle). It takes the bus's
`Observation` record (`vehicle_link.bus.schema`). The package exports the public names of
`datatypes` and `tracker`. Mission frame (local ENU, m, m/s), ground-station clock (s).

    tracker = TargetTracker(TrackerConfig(q=0.5))
    verdict = tracker.submit(Observation(observer=2, t=t, seq=k, p=(x, y), h_acc=1.5), now=clock())
    estimate = tracker.estimate_at(clock())   # e.g. at 10 Hz; estimate.usable, .as_dict()
"""

from estimator import datatypes, tracker
from estimator.datatypes import *  # noqa: F403
from estimator.tracker import *  # noqa: F403

__all__ = datatypes.__all__ + tracker.__all__
