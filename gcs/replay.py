"""`swarm replay FOLDER`: recompute the target estimate and the metrics of a recorded flight.

The logged observations go through a fresh `TargetTracker` in their arrival order (with
their arrival times as the tracker's clock); the estimate is re-evaluated at every time the
ground station published one, after the observations it had fused (its `fused_up_to`), and
the metrics are computed from the log exactly as `swarm up` computes them live, over the
run's own window (the `duration` of its metrics.json, when it has one: `swarm up
--duration` flies less than the scenario's). The output compares both with what the run
recorded. A log from before estimates said what they had fused is replayed by arrival
time: an observation that arrived within ARRIVAL_SLACK after a publication counts as fused
by it (the ground station and its recorder receive each sample on separate callbacks), and
there the two can differ by one update.
"""

from __future__ import annotations

import json
import math
from bisect import bisect_left
from pathlib import Path
from typing import Any

import numpy as np

from estimator import TargetTracker, TrackerConfig
from gcs.flight import Flight, flight_metrics, read_flight, with_estimates
from gcs.station import NONE_FUSED, tracker_config
from vehicle_link.bus.schema import TargetEstimate

#: An observation that arrived this close (s) after an estimate was published counts as
#: fused by it: the ground station publishes right after each observation, while the log
#: stamps the observation's arrival on its own callback, a fraction of a millisecond apart.
ARRIVAL_SLACK = 0.002
#: Replayed and live estimates closer than this (m) count as identical.
IDENTICAL = 1e-6


def replay_estimates(flight: Flight, config: TrackerConfig | None = None) -> list[TargetEstimate]:
    """The estimates a fresh tracker gives at the logged estimate times."""
    tracker = TargetTracker(config or tracker_config(flight.scenario))
    arrivals = sorted(flight.observations, key=lambda item: item[0])
    where: dict[tuple[int, int], list[int]] = {}
    for j, (_, obs) in enumerate(arrivals):
        where.setdefault((obs.observer, obs.seq), []).append(j)
    replayed: list[TargetEstimate] = []
    k = 0
    for logged in sorted(flight.estimates, key=lambda e: e.t):
        stop = _fused_stop(logged, where, k)
        while k < len(arrivals) and (
            k < stop if stop is not None else arrivals[k][0] <= logged.t + ARRIVAL_SLACK
        ):
            rx, obs = arrivals[k]
            tracker.submit(obs, now=rx)
            k += 1
        estimate = tracker.estimate_at(logged.t)
        if not estimate.usable:
            continue
        x = np.asarray(estimate.state, dtype=float)
        replayed.append(
            TargetEstimate(
                t=logged.t,
                seq=logged.seq,
                x=(float(x[0]), float(x[1]), float(x[2]), float(x[3])),
                cov=tuple(float(c) for c in np.asarray(estimate.covariance).ravel()),
                status=str(estimate.status.value),
                fused_up_to=logged.fused_up_to,
            )
        )
    return replayed


def _fused_stop(
    logged: TargetEstimate, where: dict[tuple[int, int], list[int]], k: int
) -> int | None:
    """How many arrivals the ground station had fused for this estimate (the first arrival
    of its `fused_up_to` from k on, included), None if the log does not say."""
    if logged.fused_up_to is None:
        return None
    if logged.fused_up_to == NONE_FUSED:
        return k
    indices = where.get(logged.fused_up_to, [])
    j = bisect_left(indices, k - 1)
    return indices[j] + 1 if j < len(indices) else None


def compare(live: dict[str, Any], replayed: dict[str, Any]) -> dict[str, float]:
    """Relative difference |replayed - live| / max(|live|, 1e-9) of every shared number."""
    out: dict[str, float] = {}
    for key, value in live.items():
        other = replayed.get(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if not isinstance(other, int | float) or not math.isfinite(value):
            continue
        out[key] = abs(float(other) - float(value)) / max(abs(float(value)), 1e-9)
    return out


def replay(folder: Path) -> dict[str, Any]:
    """Recomputed metrics, with the estimate agreement and the comparison with the run's
    own metrics.json when there is one."""
    flight = read_flight(folder)
    estimates = replay_estimates(flight)
    logged = {e.t: e for e in flight.estimates}
    gaps = [math.dist(e.x[:2], logged[e.t].x[:2]) for e in estimates if e.t in logged]
    recorded_path = folder / "metrics.json"
    recorded = (
        json.loads(recorded_path.read_text(encoding="utf-8")) if recorded_path.exists() else None
    )
    window = recorded.get("duration") if recorded is not None else None  # the run's window
    metrics, _ = flight_metrics(with_estimates(flight, estimates), window)
    metrics["estimate_replay_max_difference"] = max(gaps) if gaps else None
    metrics["estimate_replay_identical_fraction"] = (
        sum(gap < IDENTICAL for gap in gaps) / len(gaps) if gaps else None
    )
    if not gaps:
        why = "the replay gave no usable estimate" if flight.estimates else "no estimate logged"
        for key in ("estimate_replay_max_difference", "estimate_replay_identical_fraction"):
            metrics["unavailable"][key] = why
    if recorded is not None:
        metrics["relative_difference_to_run"] = compare(recorded, metrics)
    return metrics
