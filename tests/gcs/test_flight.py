"""Flight logs and the metrics of a flight: written, cut, read back, and measured."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from gcs.flight import Flight, Truth, flight_metrics, formation_start, read_flight
from gcs.recording import BUS_LOG, TRUTH_LOG, BusRecorder, start_flight_folder
from gcs.replay import compare, replay_estimates
from vehicle_link.bus.schema import (
    FormationCommand,
    Observation,
    TargetEstimate,
    VehicleState,
    encode,
)
from vehicle_link.flight_log import FlightLogError, JsonlWriter, read_jsonl
from vehicle_link.mission.loader import load_scenario

SCENARIO = load_scenario("paper-1")
T0 = 1_800_000_000.0  # bus clock of the synthetic flight's start


def test_a_cut_last_line_is_skipped_and_counted(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    with JsonlWriter(path) as writer:
        for i in range(3):
            writer.write({"i": i})
    with path.open("a", encoding="utf-8") as f:
        f.write('{"i": 3, "cut')  # a writer killed mid-line
    records, skipped = read_jsonl(path)
    assert [r["i"] for r in records] == [0, 1, 2]
    assert skipped == 1


def test_non_finite_numbers_are_refused(tmp_path: Path) -> None:
    with JsonlWriter(tmp_path / "log.jsonl") as writer, pytest.raises(ValueError):
        writer.write({"x": math.nan})


def test_a_non_object_line_names_the_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    path.write_text('{"a": 1}\n[1, 2]\n', encoding="utf-8")
    with pytest.raises(FlightLogError, match=r"log\.jsonl:2: expected a JSON object"):
        read_jsonl(path)


def _orbit_flight(seconds: float = 40.0, rate: float = 20.0) -> tuple[Flight, list[bytes]]:
    """A perfect run: the target still at the origin, the centre on the orbit r_d, the
    four drones on a regular tetrahedron of radius r_a around it; also its bus payloads."""
    s = SCENARIO
    r_d, r_a = s.guidance.r_d, s.laws.r_a
    tetra = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / math.sqrt(3)
    flight = Flight(scenario=s)
    payloads: list[bytes] = []
    rng = np.random.default_rng(1)
    for k in range(int(seconds * rate)):
        t = T0 + k / rate
        phase = 0.1 * (t - T0)
        centre = (r_d * math.cos(phase), r_d * math.sin(phase), 10.0)
        command = FormationCommand(
            t=t,
            seq=k + 1,
            centre=centre,
            v_c=(0.0, 0.0, 0.0),
            a_c=(0.0, 0.0, 0.0),
            members=(1, 2, 3, 4),
            r_a=r_a,
            k_s=1.0,
            k_r=1.0,
            saturation=3.0,
        )
        messages: list[object] = [command]
        for i in range(4):
            p = np.add(centre, r_a * tetra[i])
            messages.append(
                VehicleState(
                    id=i + 1,
                    t=t,
                    seq=k,
                    p=tuple(p),
                    v=(0.0, 0.0, 0.0),
                    autopilot="ardupilot",
                    mode="GUIDED",
                    armed=True,
                    status="flying",
                )
            )
        obs = Observation(
            observer=1 + k % 4, t=t - 0.01, seq=k, p=tuple(rng.normal(0.0, 0.3, 2)), h_acc=0.3
        )
        messages.append(obs)
        messages.append(
            TargetEstimate(
                t=t,
                seq=k,
                x=(0.1, 0.0, 0.0, 0.0),
                cov=tuple(float(i == j) for i in range(4) for j in range(4)),
                status="confirmed",
            )
        )
        for message in messages:
            flight.add(t, message)  # type: ignore[arg-type]
            payloads.append(encode(message))  # type: ignore[arg-type]
    frames = np.arange(T0 - 5.0, T0 + seconds + 5.0, 0.1)
    flight.truth = Truth(frames, np.zeros((frames.size, 3)), np.zeros((frames.size, 3)))
    return flight, payloads


def test_a_perfect_flight_measures_perfect() -> None:
    flight, _ = _orbit_flight()
    assert formation_start(flight) == T0
    metrics, trajectory = flight_metrics(flight, duration=30.0)
    assert trajectory.t[0] == 0.0 and trajectory.t[-1] == pytest.approx(30.0)
    assert metrics["orbit_radius_error_max"] < 1e-9
    assert metrics["sphere_radius_error_max"] < 1e-9
    assert metrics["thomson_energy_ratio"] == pytest.approx(1.0, abs=1e-5)
    assert metrics["target_rmse"] == pytest.approx(0.1)
    assert metrics["settle_time"] == 0.0


def test_the_end_to_end_settle_time_takes_running_means_in_twice_the_bands() -> None:
    """Around the estimate (0.1 m off the truth here), with every band twice as wide: a
    single estimate sample 0.15 m off late in the run does not unsettle the run (its 1 s
    running mean is 0.01 m); a 2 s stretch 0.15 m off does, until it ends."""
    flight, _ = _orbit_flight()
    estimates = flight.estimates
    metrics, _ = flight_metrics(flight, duration=30.0)
    assert metrics["settle_time_end_to_end"] == 0.0
    spike = 20 * 25  # the sample 25 s in
    flight.estimates = [
        *estimates[:spike],
        replace_x(estimates[spike], 0.25),
        *estimates[spike + 1 :],
    ]
    metrics, _ = flight_metrics(flight, duration=30.0)
    assert metrics["settle_time_end_to_end"] == 0.0
    assert metrics["orbit_radius_error_max_vs_estimate"] > 0.1  # the sample itself is out
    stretch = range(20 * 20, 20 * 22)  # 20 s to 22 s in
    flight.estimates = [replace_x(e, 0.25) if k in stretch else e for k, e in enumerate(estimates)]
    metrics, _ = flight_metrics(flight, duration=30.0)
    assert metrics["settle_time_end_to_end"] == pytest.approx(22.5, abs=0.6)


def replace_x(estimate: TargetEstimate, x: float) -> TargetEstimate:
    """The estimate moved to (x, 0)."""
    return dataclasses.replace(estimate, x=(x, 0.0, 0.0, 0.0))


def test_the_recorded_log_gives_the_live_metrics(tmp_path: Path) -> None:
    """The recorder's log, read back, measures what the live collection measured."""
    live, payloads = _orbit_flight()
    start_flight_folder(tmp_path, "paper-1")
    recorder = BusRecorder(tmp_path, SCENARIO.name)
    for payload in payloads:
        recorder.on_payload("swarm/paper-1/x", payload)
    recorder.on_payload("swarm/paper-1/vehicle/1/state", b"\xc1 garbage")
    recorder.close()
    with JsonlWriter(tmp_path / TRUTH_LOG) as truth:
        truth.write({"log": "truth"})
        for utc in live.truth.utc if live.truth else ():
            truth.write(
                {"t": 0.0, "utc": float(utc), "targets": [[0, 0, 0]], "targets_v": [[0, 0, 0]]}
            )
    flight = read_flight(tmp_path)
    assert flight.drops == {"not msgpack": 1}
    live_metrics, _ = flight_metrics(live)
    logged_metrics, _ = flight_metrics(flight)
    differences = compare(live_metrics, logged_metrics)
    assert differences and max(differences.values()) < 1e-6
    header = json.loads((tmp_path / BUS_LOG).read_text().splitlines()[0])
    assert header == {"log": "bus", "schema": 1, "mission": "paper-1"}


def test_replayed_estimates_track_the_observations() -> None:
    flight, _ = _orbit_flight()
    replayed = replay_estimates(flight)
    assert len(replayed) > 0.9 * len(flight.estimates)
    late = [e for e in replayed if e.t > T0 + 10.0]
    assert max(math.hypot(*e.x[:2]) for e in late) < 0.5  # the target sits at the origin
