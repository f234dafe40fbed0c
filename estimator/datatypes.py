"""Data types of the target tracker: estimates and verdicts out, config. Observations come
in as the bus's `Observation` record (`vehicle_link.bus.schema`).

Frames and units follow SPEC §2: positions in the mission frame (local ENU, x east, y north,
metres), velocities in m/s, times in seconds on the ground station's clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from estimator.cv_model import ellipse_axes
from vehicle_link.laws.checks import require_nonnegative, require_positive

Array = NDArray[np.float64]

__all__ = [
    "Estimate",
    "ManoeuvreModel",
    "ObserverCounts",
    "Outcome",
    "Reject",
    "TrackStatus",
    "TrackerConfig",
    "Verdict",
]


class TrackStatus(StrEnum):
    """Life cycle of the track. NONE: no observation yet; TENTATIVE: initialised, not yet
    confirmed; CONFIRMED: confirmed and observed recently; COASTING: confirmed but not
    observed for `coast_after` s (prediction only); LOST: no fused observation for
    `lost_after` s, the estimate is no longer usable."""

    NONE = "none"
    TENTATIVE = "tentative"
    CONFIRMED = "confirmed"
    COASTING = "coasting"
    LOST = "lost"


class Outcome(StrEnum):
    """What the tracker did with an observation."""

    ACCEPTED = "accepted"  # fused (or used to initialise the track)
    GATED = "gated"  # valid, but its innovation fell outside the χ² gate
    REJECTED = "rejected"  # not usable: see `Reject`


class Reject(StrEnum):
    """Why an observation was rejected before reaching the filter."""

    NON_FINITE = "non_finite"  # NaN position or velocity (the record bounds only magnitudes)
    FUTURE = "future"  # t more than `max_future` s after the arrival time
    TOO_LATE = "too_late"  # t more than `max_lag` s before the filter time
    DUPLICATE = "duplicate"  # same observer and t as an observation already held


@dataclass(frozen=True)
class Verdict:
    """The tracker's decision on one submitted observation.

    reason: "" when accepted, "gate" when gated, else a `Reject` code; detail: a
    human-readable "field: reason"; nis: the normalised innovation squared (NaN when no
    innovation was computed); refiltered: it arrived late and the filter was re-run."""

    outcome: Outcome
    reason: str = ""
    detail: str = ""
    nis: float = math.nan
    refiltered: bool = False

    @property
    def accepted(self) -> bool:
        return self.outcome is Outcome.ACCEPTED


@dataclass(frozen=True)
class ObserverCounts:
    """Per-observer tallies. accepted/gated reflect the current decisions (a late arrival
    re-filters, which can revise the decisions on the observations after it); late_refiltered
    counts arrivals that triggered a re-filter; rejected counts by `Reject` code;
    last_reason is the detail of the latest gate or reject."""

    accepted: int = 0
    gated: int = 0
    late_refiltered: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    last_reason: str = ""

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())


@dataclass(frozen=True)
class Estimate:
    """The target estimate at time t (s): state [x, y, vx, vy] (m, m/s, mission frame),
    covariance (4, 4), track status, t_update, the time (s) of the latest fused observation
    (NaN without a track), and p_manoeuvre, the IMM's manoeuvre-mode probability (NaN
    without the IMM). Arrays are read-only."""

    t: float
    state: Array
    covariance: Array
    status: TrackStatus
    t_update: float = math.nan
    p_manoeuvre: float = math.nan

    def __post_init__(self) -> None:
        for name in ("state", "covariance"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def usable(self) -> bool:
        """True for a confirmed or coasting track (what guidance may follow)."""
        return self.status in (TrackStatus.CONFIRMED, TrackStatus.COASTING)

    @property
    def position(self) -> Array:
        """(2,) position, m."""
        return self.state[:2]

    @property
    def velocity(self) -> Array:
        """(2,) velocity, m/s."""
        return self.state[2:]

    @property
    def age(self) -> float:
        """Time since the latest fused observation, s."""
        return self.t - self.t_update

    @property
    def speed(self) -> float:
        """Ground speed, m/s."""
        return math.hypot(float(self.state[2]), float(self.state[3]))

    @property
    def heading(self) -> float:
        """Course over ground (rad), clockwise from north, in [0, 2π); 0 when at rest."""
        return math.atan2(float(self.state[2]), float(self.state[3])) % (2.0 * math.pi)

    def position_ellipse(self) -> tuple[float, float, float]:
        """1-σ position ellipse: (semi_major, semi_minor) in m and the major axis's
        orientation (rad, counter-clockwise from east)."""
        return ellipse_axes(self.covariance[:2, :2])

    def as_dict(self) -> dict[str, object]:
        """A JSON-ready record (NaN becomes None): t, status, t_update, p_manoeuvre,
        state [x, y, vx, vy], covariance (4 × 4 nested lists)."""

        def clean(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {
            "t": clean(self.t),
            "status": self.status.value,
            "t_update": clean(self.t_update),
            "p_manoeuvre": clean(self.p_manoeuvre),
            "state": [clean(v) for v in self.state],
            "covariance": [[clean(v) for v in row] for row in self.covariance],
        }


@dataclass(frozen=True)
class ManoeuvreModel:
    """Manoeuvre tolerance: a two-model IMM of CV models, the quiet one with
    `TrackerConfig.q` and a manoeuvring one with q_manoeuvre (m²/s³), switching as a Markov
    chain with mean sojourn times (s) sojourn_quiet and sojourn_manoeuvre; p_initial is the
    manoeuvre probability of a new track."""

    q_manoeuvre: float = 5.0
    sojourn_quiet: float = 20.0
    sojourn_manoeuvre: float = 5.0
    p_initial: float = 0.1

    def __post_init__(self) -> None:
        require_positive(self, "q_manoeuvre", "sojourn_quiet", "sojourn_manoeuvre")
        if not 0.0 < self.p_initial < 1.0:
            raise ValueError(f"p_initial: must be in (0, 1), got {self.p_initial!r}")


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker parameters.

    q: CWNA process-noise PSD (m²/s³); gate_probability: χ² gate probability; max_lag: how
    far (s) behind the filter time an observation may be and still be fused (re-filtering);
    max_future: tolerated lead (s) of an observation's t over its arrival time; confirm_count
    accepted observations within confirm_window s of initialisation confirm a track (a
    tentative track not confirmed in time is replaced by the next observation); coast_after,
    lost_after: time (s) without a fused observation before coasting, before lost;
    init_vel_std: 1-σ (m/s) of the initial velocity when the first observation has none;
    diverged_after: that many consecutive gated observations, from at least two observers,
    re-initialise the track (0: never);
    manoeuvre: optional two-model IMM (None: a single CV model).
    """

    q: float = 0.5
    gate_probability: float = 0.9973
    max_lag: float = 1.0
    max_future: float = 1.0
    confirm_count: int = 3
    confirm_window: float = 1.0
    coast_after: float = 1.0
    lost_after: float = 5.0
    init_vel_std: float = 10.0
    diverged_after: int = 10
    manoeuvre: ManoeuvreModel | None = None

    def __post_init__(self) -> None:
        require_positive(self, "q", "confirm_window", "coast_after", "lost_after", "init_vel_std")
        require_nonnegative(self, "max_lag", "max_future")
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError(f"gate_probability: must be in (0, 1), got {self.gate_probability!r}")
        if self.diverged_after < 0:
            raise ValueError(f"diverged_after: must be >= 0, got {self.diverged_after!r}")
        if self.confirm_count < 1:
            raise ValueError(f"confirm_count: must be >= 1, got {self.confirm_count!r}")
        if not self.lost_after >= self.coast_after:
            raise ValueError("lost_after: must be >= coast_after")
        if self.manoeuvre is not None and not self.manoeuvre.q_manoeuvre > self.q:
            raise ValueError("manoeuvre: q_manoeuvre must be > q")
