"""The stateful target tracker: sequential fusion, gating, late arrivals, track life cycle.

Observations of every drone, the bus's `Observation` records, are fused one at a time in
timestamp order (ties broken by observer id) with the pure Kalman steps of
`estimator.cv_model` (or, with a manoeuvre model, of the IMM in `estimator.imm`). The
record validates itself on construction; `screen_observation` rejects, and the tracker
counts, what it lets through (a NaN position or velocity) and what is out of time.

Late arrivals. Each processed observation is kept for `max_lag` s behind the filter time
(the latest observation time seen) together with the track state after it. An observation
older than the filter time but within `max_lag` rewinds the track to the state stored just
before it and re-runs the filter over it and the later held observations in order (gating
them afresh), so the result equals in-order processing. Older ones are rejected "too_late".

Life cycle. The first observation (or the first after the track is lost) initialises a
tentative track: position from it, velocity from it when given, else 0 with 1-σ
`init_vel_std`. `confirm_count` fused observations within `confirm_window` s of the
initialisation confirm it; a tentative track not confirmed in time is replaced by the next
observation. A track with no fused observation for `coast_after` s is coasting, for
`lost_after` s lost. Gated observations do not keep a track alive. A track whose last
`diverged_after` observations, from at least two observers, were all gated has diverged
(or lost a manoeuvring target): the observation completing that run re-initialises it.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections import Counter
from collections.abc import Set
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from estimator.cv_model import (
    DIM_X,
    Array,
    gate_threshold,
    innovation,
    measurement,
    nis,
    predict,
    update,
)
from estimator.datatypes import (
    Estimate,
    ObserverCounts,
    Outcome,
    Reject,
    TrackerConfig,
    TrackStatus,
    Verdict,
)
from estimator.imm import combine, imm_predict, imm_update
from vehicle_link.bus.schema import Observation

__all__ = ["TargetTracker", "screen_observation"]


class _Belief(NamedTuple):
    """The filter's Gaussian of the target: x (4,), P (4, 4); with the IMM also each model's
    xs (n, 4), Ps (n, 4, 4) and the mode probabilities mu (n,), x, P their combination."""

    x: Array
    P: Array
    xs: Array | None = None
    Ps: Array | None = None
    mu: Array | None = None


@dataclass(frozen=True)
class _Track:
    """Immutable track state: the posterior belief at t (s, the latest fused observation),
    initialisation time, fused count towards confirmation, confirmation flag, the current
    run of consecutive gated observations and their observers."""

    belief: _Belief
    t: float
    t_init: float
    n_fused: int = 1
    confirmed: bool = False
    gated_run: int = 0
    gated_by: frozenset[int] = frozenset()


@dataclass
class _Entry:
    """A held observation, its current decision and the track state after it."""

    obs: Observation
    outcome: Outcome
    detail: str
    nis: float
    track: _Track | None


@dataclass
class _Tally:
    accepted: int = 0
    gated: int = 0
    late_refiltered: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    last_reason: str = ""

    def add(self, outcome: Outcome, sign: int) -> None:
        if outcome is Outcome.ACCEPTED:
            self.accepted += sign
        elif outcome is Outcome.GATED:
            self.gated += sign


#: Floor of an IMM mode probability, so that a mode can always come back.
_MU_FLOOR = 1e-9


def screen_observation(
    obs: Observation,
    now: float | None,
    t_filter: float,
    held: Set[tuple[int, float]],
    config: TrackerConfig,
) -> tuple[Reject, str] | None:
    """Why the tracker rejects an observation, as (code, "field: reason"), or None when it
    may be fused. The record's construction bounds the magnitudes of p (m) and v (m/s),
    which a NaN passes (the wire refuses it): that is rejected "non_finite". now: arrival
    time (s, ground-station clock; None or non-finite: not checked) for "future"; t_filter:
    the filter time (s) for "too_late"; held: (observer, t) of the held observations for
    "duplicate"; config: max_future and max_lag (s). Pure."""
    for name, vec in (("p", obs.p), ("v", obs.v)):
        if vec is not None and not all(math.isfinite(c) for c in vec):
            return Reject.NON_FINITE, f"{name}: must be finite, got {vec!r}"
    t = float(obs.t)
    if now is not None and math.isfinite(now) and t > now + config.max_future:
        return Reject.FUTURE, f"t: {t - now:.3f} s ahead of the arrival time"
    if t < t_filter - config.max_lag:
        return Reject.TOO_LATE, f"t: {t_filter - t:.3f} s behind the filter time"
    if (obs.observer, t) in held:
        return Reject.DUPLICATE, f"t: observer {obs.observer} already sent t={t}"
    return None


class TargetTracker:
    """Multi-drone target tracker. `submit` observations in any order, read `estimate_at`.

    Not thread-safe: one caller (the ground station's estimator loop) at a time."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config if config is not None else TrackerConfig()
        m = self.config.manoeuvre
        self._qs = (self.config.q, m.q_manoeuvre) if m is not None else ()
        self._sojourn = (m.sojourn_quiet, m.sojourn_manoeuvre) if m is not None else ()
        self._tallies: dict[int, _Tally] = {}
        self.reset()

    def reset(self) -> None:
        """Forget the track, the history and the counters."""
        self._entries: list[_Entry] = []
        self._keys: list[tuple[float, int]] = []
        self._held: set[tuple[int, float]] = set()
        self._base: _Track | None = None  # the track before the first held entry
        self._t_filter = -math.inf
        self._tallies.clear()

    # ------------------------------------------------------------------ public API

    @property
    def filter_time(self) -> float:
        """Latest observation time processed (s); -inf before the first."""
        return self._t_filter

    def submit(self, obs: Observation, now: float | None = None) -> Verdict:
        """Fuse one observation, or reject and count it (`screen_observation`); never raises.

        now: arrival time on the ground-station clock (s); when given, an observation more
        than `max_future` s ahead of it is rejected "future" (a non-finite `now` is
        ignored)."""
        problem = screen_observation(obs, now, self._t_filter, self._held, self.config)
        if problem is not None:
            return self._reject(obs, *problem)

        key = (float(obs.t), obs.observer)
        index = bisect_left(self._keys, key)
        late = index < len(self._keys)
        self._keys.insert(index, key)
        self._entries.insert(index, _Entry(obs, Outcome.REJECTED, "", math.nan, None))
        self._held.add((obs.observer, obs.t))
        tally = self._tally(obs.observer)
        if late:
            tally.late_refiltered += 1
        self._refilter(index)
        entry = self._entries[index]
        self._t_filter = max(self._t_filter, float(obs.t))
        self._prune()
        return Verdict(
            outcome=entry.outcome,
            reason="gate" if entry.outcome is Outcome.GATED else "",
            detail=entry.detail,
            nis=entry.nis,
            refiltered=late,
        )

    def estimate_at(self, t: float) -> Estimate:
        """The estimate at time t (s), predicted from the latest track state at or before t
        (between observations, e.g. for 10 Hz publishing). Does not change the tracker.
        A t before the held history is retrodicted from the oldest state (approximate)."""
        if not math.isfinite(t):
            raise ValueError(f"t: must be finite, got {t!r}")
        track = self._track_at(t)
        if track is None:
            nan4 = np.full(DIM_X, math.nan)
            return Estimate(t, nan4, np.full((DIM_X, DIM_X), math.nan), TrackStatus.NONE)
        prior = self._predict(track.belief, t - track.t)
        p_manoeuvre = math.nan if prior.mu is None else float(prior.mu[1])
        return Estimate(t, prior.x, prior.P, self._status(track, t), track.t, p_manoeuvre)

    def counts(self) -> dict[int, ObserverCounts]:
        """Per-observer tallies, by observer id."""
        return {
            k: ObserverCounts(
                v.accepted, v.gated, v.late_refiltered, dict(v.rejected), v.last_reason
            )
            for k, v in sorted(self._tallies.items())
        }

    # ------------------------------------------------------------------ internals

    def _tally(self, observer: int) -> _Tally:
        tally = self._tallies.get(observer)
        if tally is None:
            tally = self._tallies[observer] = _Tally()
        return tally

    def _reject(self, obs: Observation, code: Reject, detail: str) -> Verdict:
        tally = self._tally(obs.observer)
        tally.rejected[code.value] += 1
        tally.last_reason = detail
        return Verdict(Outcome.REJECTED, code.value, detail)

    def _refilter(self, start: int) -> None:
        """Re-run the filter over the held entries from `start` on."""
        track = self._entries[start - 1].track if start > 0 else self._base
        for entry in self._entries[start:]:
            track, outcome, detail, value = self._fuse(track, entry.obs)
            if outcome is not entry.outcome:
                tally = self._tally(entry.obs.observer)
                tally.add(entry.outcome, -1)
                tally.add(outcome, +1)
                if outcome is Outcome.GATED:
                    tally.last_reason = detail
            entry.outcome, entry.detail, entry.nis, entry.track = outcome, detail, value, track

    def _prune(self) -> None:
        """Drop the entries older than max_lag behind the filter time."""
        cut = bisect_left(self._keys, (self._t_filter - self.config.max_lag, -math.inf))
        if cut > 0:
            self._base = self._entries[cut - 1].track
            for entry in self._entries[:cut]:
                self._held.discard((entry.obs.observer, entry.obs.t))
            del self._entries[:cut]
            del self._keys[:cut]

    def _track_at(self, t: float) -> _Track | None:
        i = bisect_right(self._keys, (t, math.inf))
        return self._entries[i - 1].track if i > 0 else self._base

    def _status(self, track: _Track, t: float) -> TrackStatus:
        silence = t - track.t
        if silence > self.config.lost_after:
            return TrackStatus.LOST
        if not track.confirmed:
            return TrackStatus.TENTATIVE
        if silence > self.config.coast_after:
            return TrackStatus.COASTING
        return TrackStatus.CONFIRMED

    def _initialise(self, obs: Observation) -> _Track:
        cfg = self.config
        z, _, R = measurement(obs)
        if len(z) == DIM_X:
            x, P = z, R
        else:
            v2 = cfg.init_vel_std**2
            x, P = np.array([*z, 0.0, 0.0]), np.diag([*np.diag(R), v2, v2])
        belief = _Belief(x, P)
        if cfg.manoeuvre is not None:
            p = cfg.manoeuvre.p_initial
            belief = _Belief(x, P, np.stack([x, x]), np.stack([P, P]), np.array([1.0 - p, p]))
        t = float(obs.t)
        return _Track(belief, t, t, confirmed=cfg.confirm_count <= 1)

    def _fuse(self, track: _Track | None, obs: Observation) -> tuple[_Track, Outcome, str, float]:
        """One sequential step: (track after, outcome, detail, NIS). Observations reach it
        in timestamp order, so obs.t >= track.t."""
        cfg = self.config
        t = float(obs.t)
        if (
            track is None
            or t - track.t > cfg.lost_after
            or (not track.confirmed and t - track.t_init > cfg.confirm_window)
        ):
            return self._initialise(obs), Outcome.ACCEPTED, "initialised", math.nan

        z, H, R = measurement(obs)
        limit = gate_threshold(len(z), cfg.gate_probability)
        prior = self._predict(track.belief, t - track.t)
        value = nis(*innovation(prior.x, prior.P, z, H, R))
        if not value <= limit:
            run, by = track.gated_run + 1, track.gated_by | {obs.observer}
            if cfg.diverged_after and run >= cfg.diverged_after and len(by) >= 2:
                return self._initialise(obs), Outcome.ACCEPTED, "re-initialised", value
            gated = replace(track, gated_run=run, gated_by=by)
            return gated, Outcome.GATED, f"gate: NIS {value:.3g} > {limit:.3g}", value

        fused = track.n_fused + 1 if t - track.t_init <= cfg.confirm_window else track.n_fused
        confirmed = track.confirmed or fused >= cfg.confirm_count
        new = _Track(
            self._update(prior, z, H, R), t, track.t_init, n_fused=fused, confirmed=confirmed
        )
        return new, Outcome.ACCEPTED, "", value

    def _predict(self, belief: _Belief, dt: float) -> _Belief:
        """The belief predicted over dt s; with the IMM, the models' priors and their
        predicted probabilities c̄, by which x, P combine them."""
        if belief.mu is None:
            return _Belief(*predict(belief.x, belief.P, dt, self.config.q))
        assert belief.xs is not None and belief.Ps is not None
        xs, Ps, c = imm_predict(belief.xs, belief.Ps, belief.mu, dt, self._qs, self._sojourn)
        return _Belief(*combine(xs, Ps, c), xs, Ps, c)

    def _update(self, prior: _Belief, z: Array, H: Array, R: Array) -> _Belief:
        """The Kalman update of a predicted belief by z = H x + v, v ~ N(0, R); with the IMM,
        of each model, the mode probabilities floored at _MU_FLOOR and x, P the models
        combined with them."""
        if prior.mu is None:
            return _Belief(*update(prior.x, prior.P, z, H, R))
        assert prior.xs is not None and prior.Ps is not None
        xs, Ps, mu = imm_update(prior.xs, prior.Ps, prior.mu, z, H, R)
        mu = np.maximum(mu, _MU_FLOOR)
        mu /= mu.sum()
        return _Belief(*combine(xs, Ps, mu), xs, Ps, mu)
