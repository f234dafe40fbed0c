"""Target fusion throughput: observations fused per CPU second (issue #5 benchmark).

Run: `.venv/bin/python -m bench.fusion [SECONDS]` (default 10 s of simulated reports).

One target (3 m/s, turning at 0.05 rad/s) seen by N = 5, 10, 20, 50 observers, each
reporting at 10 Hz with its own phase. Every report is what the emulator's camera gives:
the position with Gaussian noise of h_acc = 0.3 m + 0.02 m per metre of range (each camera
10-40 m from the target) and the velocity with vel_acc = 0.2 m/s. The same reports go into a
fresh `TargetTracker` (default configuration) twice:

* ordered: in timestamp order, each arriving 10 ms after its time of validity;
* jittered: in arrival order, arrival = time + 5-30 ms, and 5 % of them late by 100-400 ms
  (radio retries): each late one rewinds the tracker and re-filters what came after it.

Baseline in the same run: one bare filterpy `KalmanFilter` predict + update per report (same
matrices, no gating, no history, no life cycle). Printed per N: µs of CPU per report, reports
fused per CPU second, the multiple of the real report rate (N × 10 Hz) one core absorbs,
and the position RMSE (m) of the estimate against the truth, as a check that the filter is
tracking. CPU time is the process's (`time.process_time`); BLAS threads are pinned to 1.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
from filterpy.kalman import KalmanFilter  # noqa: E402

from bench.common import machine_line  # noqa: E402
from estimator import TargetTracker  # noqa: E402
from estimator.cv_model import measurement, process_noise, transition_matrix  # noqa: E402
from vehicle_link.bus.schema import Observation  # noqa: E402

OBSERVERS = (5, 10, 20, 50)
RATE = 10.0  # Hz per observer
SPEED, TURN = 3.0, 0.05  # m/s, rad/s
SIGMA_VEL = 0.2  # m/s
LATE_FRACTION = 0.05
CHUNK = 200  # reports per timed chunk (the RMSE is sampled between chunks, untimed)


def truth(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Target position (K, 2) m and velocity (K, 2) m/s on a circle of radius SPEED/TURN."""
    heading = TURN * t
    radius = SPEED / TURN
    p = np.stack([radius * np.sin(heading), radius * (1.0 - np.cos(heading))], axis=1)
    v = np.stack([SPEED * np.cos(heading), SPEED * np.sin(heading)], axis=1)
    return p, v


@dataclass(frozen=True)
class Feed:
    """Reports in arrival order, their arrival times (s) and their true positions (m)."""

    reports: list[Observation]
    arrival: np.ndarray
    truth: np.ndarray
    late: int


def reports(n: int, seconds: float, rng: np.random.Generator, jitter: bool) -> Feed:
    """n observers at RATE Hz for `seconds` s, sorted by arrival."""
    phase = rng.uniform(0.0, 1.0 / RATE, n)
    ranges = rng.uniform(10.0, 40.0, n)
    ticks = np.arange(int(seconds * RATE))
    t = (phase[:, None] + ticks[None, :] / RATE).ravel()
    who = np.repeat(np.arange(n), len(ticks))
    p, v = truth(t)
    h_acc = 0.3 + 0.02 * ranges[who]
    z = p + rng.normal(size=p.shape) * h_acc[:, None]
    zv = v + rng.normal(size=v.shape) * SIGMA_VEL
    if jitter:
        delay = rng.uniform(0.005, 0.030, len(t))
        late = rng.random(len(t)) < LATE_FRACTION
        delay[late] += rng.uniform(0.1, 0.4, int(late.sum()))
    else:
        delay, late = np.full(len(t), 0.010), np.zeros(len(t), dtype=bool)
    order = np.lexsort((who, t + delay))
    obs = [
        Observation(
            int(who[k]) + 1, float(t[k]), int(k % len(ticks)), (float(z[k, 0]), float(z[k, 1])),
            float(h_acc[k]), (float(zv[k, 0]), float(zv[k, 1])), SIGMA_VEL,
        )
        for k in order
    ]  # fmt: skip
    return Feed(obs, (t + delay)[order], p[order], int(late.sum()))


def fuse(feed: Feed) -> tuple[float, float, int]:
    """(CPU s per report, position RMSE m, reports re-filtered) of a TargetTracker."""
    tracker = TargetTracker()
    cpu, errors, refiltered = 0.0, [], 0
    for start in range(0, len(feed.reports), CHUNK):
        stop = min(start + CHUNK, len(feed.reports))
        t0 = time.process_time()
        for k in range(start, stop):
            refiltered += tracker.submit(feed.reports[k], now=float(feed.arrival[k])).refiltered
        cpu += time.process_time() - t0
        t_f = tracker.filter_time
        estimate = tracker.estimate_at(t_f)
        if estimate.usable and t_f > 2.0:  # after the initial transient
            errors.append(float(np.hypot(*(estimate.position - truth(np.array([t_f]))[0][0]))))
    return cpu / len(feed.reports), math.sqrt(float(np.mean(np.square(errors)))), refiltered


def bare_filterpy(feed: Feed) -> float:
    """CPU s per report of a bare filterpy predict + update over the reports in order."""
    kf = KalmanFilter(dim_x=4, dim_z=4)
    first = feed.reports[0]
    kf.x = np.array([[first.p[0]], [first.p[1]], [0.0], [0.0]])
    kf.P = np.diag([1.0, 1.0, 100.0, 100.0])
    t_prev = first.t
    t0 = time.process_time()
    for obs in feed.reports:
        dt = obs.t - t_prev
        t_prev = obs.t
        kf.predict(F=transition_matrix(dt), Q=process_noise(dt, 0.5))
        z, H, R = measurement(obs)
        kf.update(z[:, None], R=R, H=H)
    return (time.process_time() - t0) / len(feed.reports)


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    print(f"machine: {machine_line()}")
    print(
        f"1 target, observers at {RATE:g} Hz each, {seconds:g} s of reports per row; "
        "CPU time of this process; BLAS pinned to 1 thread"
    )
    print(
        f"{'N':>3} {'reports/s':>9} {'bare us':>8} {'ordered us':>10} {'jitter us':>9} "
        f"{'late %':>6} {'refilt':>6} {'fused/CPU s':>11} {'x real':>7} {'x real ord':>10} "
        f"{'tracker/bare':>12} {'RMSE m':>6}"
    )
    rng = np.random.default_rng(0)
    for n in OBSERVERS:
        ordered = reports(n, seconds, rng, jitter=False)
        jittered = reports(n, seconds, rng, jitter=True)
        bare = bare_filterpy(ordered)
        per_ordered, _, _ = fuse(ordered)
        per_jitter, rmse, refiltered = fuse(jittered)
        real = n * RATE
        print(
            f"{n:>3} {real:>9.0f} {bare * 1e6:8.1f} {per_ordered * 1e6:10.1f} "
            f"{per_jitter * 1e6:9.1f} {100 * jittered.late / len(jittered.reports):6.1f} "
            f"{refiltered:6d} {1 / per_jitter:11.0f} {1 / per_jitter / real:7.1f} "
            f"{1 / per_ordered / real:10.1f} {per_ordered / bare:12.1f} {rmse:6.2f}"
        )
    print(
        "fused/CPU s and x real: jittered feed; x real = reports one core fuses per second "
        "over the reports arriving per second; refilt = arrivals that re-filtered"
    )


if __name__ == "__main__":
    main()
