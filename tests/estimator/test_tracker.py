"""The stateful tracker: gating, late arrivals, the life cycle, bad input, the API."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator import (
    ManoeuvreModel,
    Outcome,
    Reject,
    TargetTracker,
    TrackerConfig,
    TrackStatus,
    screen_observation,
)
from estimator.cv_model import predict
from tests.estimator.truth import schedule
from vehicle_link.bus.schema import SCHEMA_VERSION, BusDecodeError, Observation, decode

V_TRUE = np.array([2.0, -1.0])  # m/s


def truth_at(t: float) -> np.ndarray:
    return np.array([10.0, 5.0]) + V_TRUE * t


def observations(
    n: int, duration: float, sigma: float = 1.0, seed: int = 0, velocity_from: int | None = None
) -> list[Observation]:
    """n drones (index d, vehicle id d + 1) at 10 Hz observing the straight-line target;
    drones d >= velocity_from also report velocity (0.3 m/s 1-σ)."""
    rng = np.random.default_rng(seed)
    out = []
    for t, d in zip(*schedule(n, duration), strict=True):
        x, y = truth_at(t) + sigma * rng.standard_normal(2)
        p = (float(x), float(y))
        if velocity_from is not None and d >= velocity_from:
            vx, vy = V_TRUE + 0.3 * rng.standard_normal(2)
            out.append(Observation(int(d) + 1, float(t), 0, p, sigma, (float(vx), float(vy)), 0.3))
        else:
            out.append(Observation(int(d) + 1, float(t), 0, p, sigma))
    return out


def feed(tracker: TargetTracker, obs: list[Observation]) -> list:
    return [tracker.submit(o) for o in obs]


def sigma_errors(tracker: TargetTracker, t: float) -> np.ndarray:
    """Position error (m) at t in units of the estimate's 1-σ, per axis."""
    est = tracker.estimate_at(t)
    return (est.position - truth_at(t)) / np.sqrt(np.diag(est.covariance)[:2])


# --------------------------------------------------------------------------- gating


def test_outlier_burst_is_gated_and_counted_for_its_observer():
    obs = observations(3, 8.0, sigma=1.0, seed=3)
    burst = [i for i, o in enumerate(obs) if o.observer == 2 and o.t >= 4.0][:10]
    for i in burst:  # 50 m off, with the drone's usual accuracy claim
        o = obs[i]
        obs[i] = replace(o, p=(o.p[0] + 50.0, o.p[1]))
    tracker = TargetTracker(TrackerConfig(q=0.05))
    worst = 0.0
    for i, o in enumerate(obs):
        verdict = tracker.submit(o)
        if i in burst:
            assert verdict.outcome is Outcome.GATED
            assert verdict.reason == "gate" and verdict.nis > 100
        if o.t >= 4.0:
            worst = max(worst, float(np.abs(sigma_errors(tracker, o.t)).max()))
    counts = tracker.counts()
    assert counts[2].gated == 10
    assert counts[2].last_reason.startswith("gate: NIS")
    assert counts[1].gated + counts[3].gated <= 2  # the good drones: the gate's 0.27 %
    assert worst < 3.5, f"estimate strayed {worst:.2f} sigma from the truth during the burst"
    assert tracker.estimate_at(obs[-1].t).status is TrackStatus.CONFIRMED


# --------------------------------------------------------------------------- late arrivals


def final(tracker: TargetTracker, t: float) -> tuple[np.ndarray, np.ndarray]:
    est = tracker.estimate_at(t)
    return est.state, est.covariance


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    synchronous=st.booleans(),
    max_lag=st.sampled_from([0.3, 1.0]),
    imm=st.booleans(),
)
def test_shuffled_arrival_within_max_lag_equals_ordered(seed, synchronous, max_lag, imm):
    """Arrival = t + a random delay < max_lag, processed in arrival order: the same final
    estimate (and tallies) as in-order arrival. Synchronous drones share timestamps."""
    rng = np.random.default_rng(seed)
    obs = observations(3, 2.0, sigma=1.0, seed=seed % 1000, velocity_from=2)
    if synchronous:
        obs = [Observation(o.observer, round(o.t, 1), 0, o.p, o.h_acc) for o in obs]
    obs[17] = Observation(obs[17].observer, obs[17].t, 0, (80.0, -40.0), 1.0)  # one outlier
    arrival = np.array([o.t for o in obs]) + rng.uniform(0.0, 0.95 * max_lag, len(obs))
    cfg = TrackerConfig(q=0.1, max_lag=max_lag, manoeuvre=ManoeuvreModel() if imm else None)
    ordered, shuffled = TargetTracker(cfg), TargetTracker(cfg)
    feed(ordered, obs)
    for i in np.argsort(arrival, kind="stable"):
        verdict = shuffled.submit(obs[i], now=float(arrival[i]))
        assert verdict.outcome is not Outcome.REJECTED
    t_end = obs[-1].t + 0.05
    for a, b in zip(final(ordered, t_end), final(shuffled, t_end), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    for c_o, c_s in zip(ordered.counts().values(), shuffled.counts().values(), strict=True):
        assert (c_o.accepted, c_o.gated) == (c_s.accepted, c_s.gated)
    assert sum(c.late_refiltered for c in shuffled.counts().values()) > 0


def test_late_observation_is_refiltered_in_order():
    obs = observations(2, 2.0, seed=1)
    late = obs.pop(30)  # t = 1.5 s, arrives after t = 1.95 s
    reference, tracker = TargetTracker(), TargetTracker()
    feed(reference, [*obs[:30], late, *obs[30:]])
    feed(tracker, obs)
    verdict = tracker.submit(late)
    assert verdict.accepted and verdict.refiltered
    assert tracker.counts()[late.observer].late_refiltered == 1
    t_end = obs[-1].t
    np.testing.assert_array_equal(final(tracker, t_end)[0], final(reference, t_end)[0])


def test_too_late_is_rejected_and_counted():
    tracker = TargetTracker(TrackerConfig(max_lag=0.5))
    feed(tracker, observations(2, 2.0, seed=2))
    before = final(tracker, 2.0)
    t_filter = tracker.filter_time
    verdict = tracker.submit(Observation(1, t_filter - 0.51, 0, (12.0, 4.0), 1.0))
    assert verdict.outcome is Outcome.REJECTED and verdict.reason == Reject.TOO_LATE
    assert tracker.counts()[1].rejected == {"too_late": 1}
    for a, b in zip(before, final(tracker, 2.0), strict=True):
        np.testing.assert_array_equal(a, b)
    # exactly max_lag behind is still taken (and re-filtered)
    assert tracker.submit(Observation(1, t_filter - 0.5, 0, (12.0, 4.0), 1.0)).refiltered


def test_duplicate_is_rejected():
    tracker = TargetTracker()
    o = Observation(4, 1.0, 0, (0.0, 0.0), 1.0)
    assert tracker.submit(o).accepted
    assert tracker.submit(o).reason == Reject.DUPLICATE
    assert tracker.counts()[4].accepted == 1


# --------------------------------------------------------------------------- life cycle

LIFE = TrackerConfig(q=0.1, confirm_count=3, confirm_window=1.0, coast_after=1.0, lost_after=3.0)
EPS = 1e-6


def test_life_cycle_transitions_at_the_configured_times():
    tracker = TargetTracker(LIFE)
    assert tracker.estimate_at(0.0).status is TrackStatus.NONE
    assert not tracker.estimate_at(0.0).usable
    statuses = []
    for o in observations(1, 0.3):
        tracker.submit(o)
        statuses.append(tracker.estimate_at(o.t).status)
    assert statuses == [TrackStatus.TENTATIVE, TrackStatus.TENTATIVE, TrackStatus.CONFIRMED]
    t_last = 0.2
    expected = [
        (t_last + 1.0 - EPS, TrackStatus.CONFIRMED),
        (t_last + 1.0 + EPS, TrackStatus.COASTING),
        (t_last + 3.0 - EPS, TrackStatus.COASTING),
        (t_last + 3.0 + EPS, TrackStatus.LOST),
        (t_last + 100.0, TrackStatus.LOST),
    ]
    for t, status in expected:
        est = tracker.estimate_at(t)
        assert est.status is status, t
        assert est.usable == (status in (TrackStatus.CONFIRMED, TrackStatus.COASTING))
        assert est.t_update == pytest.approx(t_last)
        assert est.age == pytest.approx(t - t_last)


def test_coasting_covariance_grows():
    tracker = TargetTracker(LIFE)
    feed(tracker, observations(2, 1.0))
    ts = np.linspace(1.0, 4.0, 31)
    traces = [np.trace(tracker.estimate_at(t).covariance[:2, :2]) for t in ts]
    axes = [tracker.estimate_at(t).position_ellipse()[0] for t in ts]
    assert np.all(np.diff(traces) > 0) and np.all(np.diff(axes) > 0)


def test_coasting_track_resumes_without_reinitialising():
    tracker = TargetTracker(LIFE)
    feed(tracker, observations(2, 1.0))
    t = 0.95 + 2.0  # coasting, not yet lost
    assert tracker.estimate_at(t).status is TrackStatus.COASTING
    x, y = truth_at(t)
    tracker.submit(Observation(1, t, 0, (float(x), float(y)), 1.0))
    est = tracker.estimate_at(t)
    assert est.status is TrackStatus.CONFIRMED
    np.testing.assert_allclose(est.velocity, V_TRUE, atol=0.6)  # the velocity was kept


def test_reacquisition_after_lost_starts_a_tentative_track():
    tracker = TargetTracker(LIFE)
    feed(tracker, observations(2, 1.0))
    t0 = 0.95 + 3.5
    new = [Observation(1, t0 + 0.1 * k, 0, (-50.0 + 0.1 * k, 20.0), 2.0) for k in range(3)]
    verdict = tracker.submit(new[0])
    assert verdict.accepted and verdict.detail == "initialised"
    est = tracker.estimate_at(t0)
    assert est.status is TrackStatus.TENTATIVE
    np.testing.assert_array_equal(est.state, [-50.0, 20.0, 0.0, 0.0])
    np.testing.assert_array_equal(np.diag(est.covariance), [4.0, 4.0, 100.0, 100.0])
    feed(tracker, new[1:])
    assert tracker.estimate_at(new[-1].t).status is TrackStatus.CONFIRMED


def test_unconfirmed_tentative_track_is_replaced():
    """A track started by a stray observation gates the real ones, fails to confirm within
    confirm_window and is replaced by the next observation."""
    tracker = TargetTracker(LIFE)
    tracker.submit(Observation(1, 0.0, 0, (300.0, 300.0), 1.0))
    verdicts = feed(tracker, [o for o in observations(1, 2.0) if o.t > 0])
    outcomes = [v.outcome for v in verdicts]
    assert outcomes[:10] == [Outcome.GATED] * 10  # t = 0.1 .. 1.0
    assert verdicts[10].detail == "initialised"  # t = 1.1
    est = tracker.estimate_at(2.0)
    assert est.status is TrackStatus.CONFIRMED
    assert np.all(np.abs(est.position - truth_at(2.0)) < 3.0)


def test_gated_observations_do_not_keep_a_track_alive():
    tracker = TargetTracker(LIFE)
    feed(tracker, observations(1, 1.0))
    for k in range(1, 40):  # 4 s of far-off reports
        tracker.submit(Observation(1, 0.9 + 0.1 * k, 0, (500.0, 500.0), 1.0))
    assert tracker.counts()[1].gated == 30  # until the track is lost (3 s), then a new one
    assert tracker.estimate_at(4.8).status is TrackStatus.CONFIRMED
    assert tracker.estimate_at(4.8).position == pytest.approx([500.0, 500.0])


# --------------------------------------------------------------------------- estimates


def test_estimate_at_does_not_change_the_tracker():
    obs = observations(3, 2.0, seed=5)
    quiet, queried = TargetTracker(), TargetTracker()
    feed(quiet, obs)
    for o in obs:
        queried.submit(o)
        for dt in (-0.3, 0.0, 0.05, 7.0):
            queried.estimate_at(o.t + dt)
    for a, b in zip(final(quiet, 2.5), final(queried, 2.5), strict=True):
        np.testing.assert_array_equal(a, b)


def test_estimate_between_and_before_observations():
    tracker = TargetTracker(TrackerConfig(q=0.3))
    obs = observations(2, 2.0, seed=6)
    estimates = {}
    for o in obs:
        tracker.submit(o)
        estimates[o.t] = tracker.estimate_at(o.t)
    last = estimates[obs[-1].t]
    x, P = predict(np.asarray(last.state), np.asarray(last.covariance), 0.37, 0.3)
    ahead = tracker.estimate_at(obs[-1].t + 0.37)
    np.testing.assert_allclose(ahead.state, x, atol=1e-12)
    np.testing.assert_allclose(ahead.covariance, P, atol=1e-12)
    # a past time inside the history is answered from the state held then
    past = obs[-5]
    np.testing.assert_array_equal(tracker.estimate_at(past.t).state, estimates[past.t].state)
    with pytest.raises(ValueError, match=r"^t:"):
        tracker.estimate_at(math.nan)


def test_estimate_helpers_and_immutability():
    tracker = TargetTracker()
    feed(tracker, observations(3, 3.0, velocity_from=0))
    est = tracker.estimate_at(3.0)
    assert est.speed == pytest.approx(math.hypot(*V_TRUE), abs=0.2)
    assert est.heading == pytest.approx(math.atan2(V_TRUE[0], V_TRUE[1]), abs=0.1)
    major, minor, _ = est.position_ellipse()
    assert 0 < minor <= major < 1.0
    with pytest.raises(ValueError):
        est.state[0] = 1.0  # read-only


def test_velocity_observation_initialises_and_sharpens_velocity():
    with_v, without_v = TargetTracker(), TargetTracker()
    first = Observation(1, 0.0, 0, (1.0, 2.0), 1.5, (3.0, -4.0), 0.5)
    with_v.submit(first)
    est = with_v.estimate_at(0.0)
    np.testing.assert_array_equal(est.state, [1.0, 2.0, 3.0, -4.0])
    np.testing.assert_array_equal(np.diag(est.covariance), [2.25, 2.25, 0.25, 0.25])
    feed(with_v, observations(2, 2.0, velocity_from=0)[1:])
    feed(without_v, observations(2, 2.0))
    var_with = np.diag(with_v.estimate_at(2.0).covariance)[2:]
    var_without = np.diag(without_v.estimate_at(2.0).covariance)[2:]
    assert np.all(var_with < 0.5 * var_without)


def test_velocity_without_accuracy_is_ignored():
    """The record refuses a velocity without its accuracy; the agent sends the position
    alone then, which starts the track at rest."""
    with pytest.raises(ValueError, match=r"^vel_acc:"):
        Observation(1, 0.0, 0, (1.0, 2.0), 1.5, (3.0, -4.0), math.nan)
    tracker = TargetTracker()
    tracker.submit(Observation(1, 0.0, 0, (1.0, 2.0), 1.5))
    np.testing.assert_array_equal(tracker.estimate_at(0.0).velocity, [0.0, 0.0])


# --------------------------------------------------------------------------- bad input

#: Payload fields the bus record refuses (`decode`, the ground station's and the replay's
#: only way in), naming the field: the tracker never sees them.
VALID = {"observer": 1, "t": 1.0, "seq": 0, "p": [0.0, 0.0], "h_acc": 1.0}
REFUSED = [
    ({"t": math.nan}, "t:"),
    ({"p": [math.inf, 0.0]}, "p[0]:"),
    ({"p": [0.0, -math.inf]}, "p[1]:"),
    ({"h_acc": -1.0}, "h_acc:"),
    ({"h_acc": 0.0}, "h_acc:"),
    ({"h_acc": math.nan}, "h_acc:"),
    ({"v": [1.0, 1.0], "vel_acc": -0.5}, "vel_acc:"),
    ({"v": [math.inf, 1.0], "vel_acc": 0.5}, "v[0]:"),
    ({"v": [1.0, None], "vel_acc": 0.5}, "v[1]:"),
    ({"t": "soon"}, "t:"),
    ({"p": [None, 0.0]}, "p[0]:"),
    ({"observer": "drone-3"}, "observer:"),
]


@pytest.mark.parametrize("change, field", REFUSED)
def test_bad_input_is_refused_by_the_record(change, field):
    data = {"_schema": SCHEMA_VERSION, "_type": Observation.TYPE, **VALID, **change}
    with pytest.raises(BusDecodeError, match=f"^{re.escape(field)}"):
        decode(msgpack.packb(data), Observation)


#: What the record's construction lets through (it bounds magnitudes, which NaN passes).
BAD = [
    (Observation(1, 1.0, 0, (math.nan, 0.0), 1.0), "p:"),
    (Observation(1, 1.0, 0, (0.0, math.nan), 1.0), "p:"),
    (Observation(1, 1.0, 0, (0.0, 0.0), 1.0, (math.nan, 1.0), 0.5), "v:"),
    (Observation(1, 1.0, 0, (0.0, 0.0), 1.0, (1.0, math.nan), 0.5), "v:"),
]


@pytest.mark.parametrize("obs, field", BAD)
def test_bad_input_is_rejected_with_a_reason(obs, field):
    tracker = TargetTracker()
    verdict = tracker.submit(obs)
    assert verdict.outcome is Outcome.REJECTED
    assert verdict.reason == Reject.NON_FINITE
    assert verdict.detail.startswith(field)
    assert tracker.counts()[1].rejected == {Reject.NON_FINITE.value: 1}
    assert tracker.counts()[1].last_reason == verdict.detail
    assert tracker.estimate_at(1.0).status is TrackStatus.NONE  # nothing reached the filter


def test_future_time_is_rejected_and_counted():
    tracker = TargetTracker(TrackerConfig(max_future=0.5))
    assert (
        tracker.submit(Observation(2, 10.6, 0, (0.0, 0.0), 1.0), now=10.0).reason == Reject.FUTURE
    )
    assert tracker.submit(Observation(2, 10.5, 0, (0.0, 0.0), 1.0), now=10.0).accepted
    assert tracker.counts()[2].rejected == {"future": 1}
    assert tracker.counts()[2].accepted == 1


#: Numbers of the record's field types: mostly plausible ones, any float (NaN and inf
#: included) or a small int.
any_number = st.one_of(
    st.floats(-100.0, 100.0),
    st.sampled_from([math.nan, math.inf, -math.inf]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-5, 5),
)


@settings(max_examples=300, deadline=None)
@given(
    observer=st.one_of(st.integers(1, 3), st.booleans()),
    t=st.one_of(st.floats(0.0, 3.0), st.integers(0, 5)),
    p=st.tuples(any_number, any_number),
    h_acc=st.one_of(st.floats(1e-3, 10.0), any_number),
    v=st.one_of(st.none(), st.tuples(any_number, any_number)),
    vel_acc=st.one_of(st.none(), st.floats(1e-3, 10.0), any_number),
    now=st.one_of(st.none(), st.floats(allow_nan=True)),
)
def test_arbitrary_input_never_raises(observer, t, p, h_acc, v, vel_acc, now):
    """Whatever the record lets be built, the tracker takes without raising."""
    try:
        obs = Observation(observer, t, 0, p, h_acc, v, vel_acc)
    except ValueError:
        return  # the record refused it
    tracker = TargetTracker()
    tracker.submit(Observation(1, 0.0, 0, (0.0, 0.0), 1.0))
    verdict = tracker.submit(obs, now=now)
    counts = tracker.counts()
    if verdict.outcome is Outcome.REJECTED:
        assert verdict.reason in {r.value for r in Reject} and verdict.detail
        assert sum(c.total_rejected for c in counts.values()) == 1
    else:
        assert screen_observation(obs, now, -math.inf, set(), tracker.config) is None
    tracker.estimate_at(1.0)  # still answers


# --------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"q": 0.0}, "q:"),
        ({"q": math.nan}, "q:"),
        ({"max_lag": -1.0}, "max_lag:"),
        ({"gate_probability": 1.0}, "gate_probability:"),
        ({"confirm_count": 0}, "confirm_count:"),
        ({"coast_after": 2.0, "lost_after": 1.0}, "lost_after:"),
    ],
)
def test_config_is_validated(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}"):
        TrackerConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"q_manoeuvre": -1.0}, "q_manoeuvre:"),
        ({"sojourn_quiet": 0.0}, "sojourn_quiet:"),
        ({"p_initial": 1.0}, "p_initial:"),
    ],
)
def test_manoeuvre_config_is_validated(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}"):
        ManoeuvreModel(**kwargs)


def test_manoeuvre_q_must_exceed_the_quiet_q():
    with pytest.raises(ValueError, match=r"^manoeuvre:"):
        TrackerConfig(q=2.0, manoeuvre=ManoeuvreModel(q_manoeuvre=1.0))


def test_estimate_record_is_json_ready():
    tracker = TargetTracker()
    empty = tracker.estimate_at(0.0).as_dict()
    assert empty["status"] == "none" and empty["state"] == [None] * 4
    tracker.submit(Observation(1, 0.0, 0, (1.0, 2.0), 1.5))
    record = tracker.estimate_at(0.5).as_dict()
    assert json.loads(json.dumps(record, allow_nan=False)) == record
    assert record["state"] == [1.0, 2.0, 0.0, 0.0] and record["status"] == "tentative"
    assert len(record["covariance"]) == 4 and record["p_manoeuvre"] is None


def test_diverged_track_is_reinitialised():
    """A confirmed track with a wrong velocity gates every drone's observations; after
    diverged_after of them (two observers) it restarts from the observation in hand."""
    tracker = TargetTracker(TrackerConfig(diverged_after=10, lost_after=5.0))
    x0, y0 = truth_at(0.0)
    for k in range(3):  # three drones agree on a target speeding south-west at 20 m/s
        t = 0.01 * k
        p = (float(x0 - 20 * t), float(y0 - 20 * t))
        tracker.submit(Observation(k + 1, t, 0, p, 0.3, (-20.0, -20.0), 0.1))
    assert tracker.estimate_at(0.02).status is TrackStatus.CONFIRMED
    real = [o for o in observations(2, 2.0) if o.t >= 0.3]
    verdicts = feed(tracker, real)
    assert [v.outcome for v in verdicts[:9]] == [Outcome.GATED] * 9
    assert verdicts[9].detail == "re-initialised"
    assert tracker.estimate_at(2.0).status is TrackStatus.CONFIRMED
    assert np.all(np.abs(tracker.estimate_at(2.0).position - truth_at(2.0)) < 3.0)


def test_one_faulty_drone_does_not_reset_the_track():
    tracker = TargetTracker(TrackerConfig(diverged_after=3))
    feed(tracker, observations(1, 1.0))
    verdicts = [
        tracker.submit(Observation(2, 1.0 + 0.01 * k, 0, (90.0, 0.0), 1.0)) for k in range(9)
    ]
    assert all(v.outcome is Outcome.GATED for v in verdicts)


def test_faulty_drones_between_good_ones_do_not_reset_the_track():
    """Outliers from two drones, each run broken by a good drone's accepted observation."""
    tracker = TargetTracker(TrackerConfig(diverged_after=3))
    obs = observations(3, 2.0, seed=8)
    for o in obs:
        faulty = o.observer > 1 and o.t >= 1.0
        off = Observation(o.observer, o.t, 0, (o.p[0] + 60, o.p[1]), 1.0)
        verdict = tracker.submit(off if faulty else o)
        assert verdict.detail != "re-initialised"
    assert tracker.counts()[2].gated == tracker.counts()[3].gated == 10


def test_late_arrival_revises_earlier_decisions_and_tallies():
    """An outlier that arrived first started the track; the earlier, good observations
    arriving late re-filter it, and the outlier is gated after all."""
    good = [Observation(1, 0.1 * k, 0, tuple(truth_at(0.1 * k)), 0.5) for k in range(4)]
    outlier = Observation(2, 0.35, 0, (70.0, 70.0), 0.5)
    tracker = TargetTracker()
    assert tracker.submit(outlier).detail == "initialised"
    assert tracker.counts()[2].accepted == 1
    for o in good:
        assert tracker.submit(o).refiltered
    counts = tracker.counts()
    assert (counts[2].accepted, counts[2].gated) == (0, 1)
    assert counts[2].last_reason.startswith("gate:")
    assert (counts[1].accepted, counts[1].late_refiltered) == (4, 4)
    np.testing.assert_allclose(tracker.estimate_at(0.3).position, truth_at(0.3), atol=0.1)
