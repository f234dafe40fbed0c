"""Flight logs and the metrics of a flight: written, cut, read back, and measured; replay,
plot and metrics of every kind of flight folder (no estimate, no truth, no formation
command, a vehicle that never reported, a log cut short)."""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread

from gcs.figures import DPI, SIZE_IN, render_run_figure
from gcs.flight import (
    Flight,
    Truth,
    flight_metrics,
    formation_start,
    read_flight,
    with_estimates,
)
from gcs.plot import load_run
from gcs.recording import BUS_LOG, TRUTH_LOG, BusRecorder, start_flight_folder
from gcs.replay import compare, replay, replay_estimates
from gcs.station import GroundStation, StationConfig
from sim_vehicle.truth_log import TruthLog
from sim_vehicle.world import World
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    FormationCommand,
    Message,
    Observation,
    StatusEvent,
    TargetEstimate,
    VehicleState,
    encode,
)
from vehicle_link.bus.zenoh_io import Bus
from vehicle_link.flight_log import FlightLogError, JsonlWriter, read_jsonl
from vehicle_link.laws.camera import CameraConfig
from vehicle_link.mission.loader import load_scenario

SCENARIO = load_scenario("paper-1")
CUED = load_scenario("paper-4")  # a [tracking] cue: the formation flies before any estimate
T0 = 1_800_000_000.0  # bus clock of the synthetic flight's start
#: Unit directions of a regular tetrahedron: the four sphere members' places.
TETRA = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / math.sqrt(3)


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
            p = np.add(centre, r_a * TETRA[i])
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


# --- flight folders recorded as `swarm gcs --record` records them ----------------------------
AGENT_RATE = 20.0  # Hz, the agents' states; the ground station steps at half that
AGENT_SPEED = 2.0  # m/s, the fake agents' speed towards their places on the sphere


class _RecordedBus:
    """The ground station's bus as its recorder sees it: every publication arrives at
    `BusRecorder.on_payload` under its key, in its wire form."""

    def __init__(self, recorder: BusRecorder) -> None:
        self.recorder = recorder

    def publish(self, key: str, message: Message) -> None:
        self.recorder.on_payload(key, encode(message))


def _xyz(x: np.ndarray) -> tuple[float, float, float]:
    return float(x[0]), float(x[1]), float(x[2])


def _record(
    folder: Path,
    monkeypatch: pytest.MonkeyPatch,
    seconds: float,
    *,
    station: bool = True,
    silent: tuple[int, ...] = (),
    truth: bool = False,
    observe_from: float | None = None,
) -> None:
    """A flight of CUED, recorded on a synthetic bus clock from T0: the agents' presence,
    status events and states (staging at the start positions, then flying towards their
    places around the commanded centre) and, with `station`, a ground station's estimates
    and formation commands; the vehicles in `silent` never come up. The vehicles have no
    cameras (no estimate), or from `observe_from` s on each one observes the target 0.2 m
    off at AGENT_RATE / 4 Hz. `truth`: the emulator's truth log beside it."""
    s = CUED
    now = T0
    monkeypatch.setattr("gcs.recording.bus_clock", lambda: now)
    monkeypatch.setattr("sim_vehicle.truth_log.bus_clock", lambda: now)
    start_flight_folder(folder, s.name)
    recorder = BusRecorder(folder, s.name)
    bus = _RecordedBus(recorder)
    gcs = None
    if station:
        gcs = GroundStation(StationConfig(scenario=s), typing.cast(Bus, bus), clock=lambda: now)
    world = World(s.targets, s.terrain_height, CameraConfig()) if truth else None
    log = TruthLog(folder / TRUTH_LOG, rate=10.0, speedup=1.0) if truth else None
    agents = [vid for vid in range(1, s.n_vehicles + 1) if vid not in silent]
    p = {vid: np.array(s.start_positions()[vid - 1], dtype=float) for vid in agents}
    status = dict.fromkeys(agents, "staging")
    for vid in agents:
        recorder.on_presence(keys.vehicle_presence(s.name, vid), True)
        if gcs is not None:
            gcs._on_presence(keys.vehicle_presence(s.name, vid), True)
    command: FormationCommand | None = None
    for k in range(int(seconds * AGENT_RATE)):
        now = T0 + k / AGENT_RATE
        for vid in agents:
            v = np.zeros(3)
            if command is not None and vid in command.members:
                if status[vid] == "staging":
                    status[vid] = "flying"
                    event = StatusEvent(id=vid, t=now, seq=k, status="flying")
                    bus.publish(keys.vehicle(s.name, vid, "status"), event)
                offset = np.add(command.centre, s.laws.r_a * TETRA[vid - 1]) - p[vid]
                distance = float(np.linalg.norm(offset))
                if distance > 0:
                    v = offset / distance * min(AGENT_SPEED, distance * AGENT_RATE)
                p[vid] = p[vid] + v / AGENT_RATE
            state = VehicleState(
                id=vid, t=now, seq=k, p=_xyz(p[vid]), v=_xyz(v), autopilot="px4",
                mode="OFFBOARD", armed=True, status=status[vid],
            )  # fmt: skip
            bus.publish(keys.vehicle(s.name, vid, "state"), state)
            if gcs is not None:
                gcs._on_state(keys.vehicle(s.name, vid, "state"), state)
            if observe_from is not None and now >= T0 + observe_from and k % 4 == 0:
                target = np.add(s.targets[0].position, (0.2, 0.0))
                obs = Observation(observer=vid, t=now, seq=k, p=(target[0], target[1]), h_acc=0.3)
                bus.publish(keys.vehicle(s.name, vid, "observation"), obs)
                if gcs is not None:
                    gcs._on_observation(keys.vehicle(s.name, vid, "observation"), obs)
        if gcs is not None and k % 2 == 0:
            command = gcs.step()
        if world is not None and log is not None:
            vehicles = [p.get(vid, np.full(3, np.nan)) for vid in range(1, s.n_vehicles + 1)]
            log.tick(now - T0, np.array(vehicles), world)
    recorder.close()
    if log is not None:
        log.close()


def _cut(folder: Path, fraction: float) -> None:
    """The bus log as a recorder killed `fraction` into the run leaves it: cut mid-line."""
    path = folder / BUS_LOG
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])


def _measured(folder: Path, tmp_path: Path) -> dict[str, Any]:
    """The flight's metrics as `swarm replay` gives them (JSON as printed), after drawing
    its figure as `swarm plot` does."""
    trajectory, metrics = load_run(folder)
    out = tmp_path / "figure.png"
    render_run_figure(trajectory, metrics, out)
    assert imread(out).shape[:2] == (round(SIZE_IN[1] * DPI), round(SIZE_IN[0] * DPI))
    replayed = replay(folder)
    assert json.dumps(replayed, allow_nan=False)  # nulls, never NaN
    return replayed


def test_a_cue_only_flight_without_truth_replays_plots_and_measures(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`swarm gcs --record` on vehicles without cameras: commands, states, no estimate,
    no truth. The target's position is unknown: the orbit and settle metrics are null with
    the reason; the sphere, the Thomson ratio and the separations are measured."""
    folder = tmp_path / "flight"
    _record(folder, monkeypatch, 20.0)
    flight = read_flight(folder)
    assert flight.commands and flight.truth is None and not flight.usable_estimates()
    metrics = _measured(folder, tmp_path)
    why = metrics["unavailable"]
    assert metrics["target_source"] is None
    for key in ("orbit_radius_error_mean", "orbit_radius_error_max", "settle_time", "settled"):
        assert metrics[key] is None and "no target position" in why[key]
    assert metrics["target_rmse"] is None and "no truth log" in why["target_rmse"]
    assert metrics["estimate_replay_max_difference"] is None
    assert why["estimate_replay_max_difference"] == "no estimate logged"
    assert metrics["formation_start_utc"] == formation_start(flight)
    assert 0.0 <= metrics["sphere_radius_error_max"] < 5.0
    assert metrics["thomson_energy_ratio"] >= 1.0 and metrics["min_separation"] > 0.5
    assert isinstance(metrics["min_obstacle_clearance"], float)  # the fakes fly through it
    flown = flight.commands[-1].t - metrics["formation_start_utc"]
    assert metrics["duration"] == pytest.approx(flown, abs=1e-6)


def test_a_cut_emulated_cue_flight_has_no_estimate_to_compare(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Emulated (truth log), no camera, the recorder killed halfway: the orbit is measured
    around the truth; what needs an estimate is null with the reason."""
    folder = tmp_path / "flight"
    _record(folder, monkeypatch, 20.0, truth=True)
    _cut(folder, 0.5)
    flight = read_flight(folder)
    assert flight.drops["log: cut line"] == 1
    metrics = _measured(folder, tmp_path)
    why = metrics["unavailable"]
    assert metrics["target_source"] == "truth"
    assert metrics["orbit_radius_error_mean"] > 0.0 and metrics["settled"] is not None
    for key in ("target_rmse", "orbit_radius_error_mean_vs_estimate", "settle_time_end_to_end"):
        assert metrics[key] is None and why[key] == "no usable target estimate during the run"
    assert 0.0 < metrics["duration"] < 10.0


def test_a_flight_without_ground_station_or_one_vehicle(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No formation command (the ground station never ran) and vehicle 4 never came up:
    the vehicles' paths are drawn and their separations measured; the formation's metrics
    and the ones vehicle 4 is needed for are null with the reasons."""
    folder = tmp_path / "flight"
    _record(folder, monkeypatch, 5.0, station=False, silent=(4,))
    metrics = _measured(folder, tmp_path)
    why = metrics["unavailable"]
    assert metrics["formation_start_utc"] is None
    assert why["formation_start_utc"] == "no formation command in the log"
    assert metrics["trajectory_start_utc"] == T0
    for key in ("sphere_radius_error_max", "thomson_energy_ratio"):
        assert metrics[key] is None and why[key] == "no formation command in the log"
    assert metrics["settled"] is None and "settled" in why
    for key in ("min_separation", "min_obstacle_clearance"):
        assert metrics[key] is None and why[key] == "no state from vehicle(s) [4]"
    assert metrics["duration"] == pytest.approx(5.0 - 1 / AGENT_RATE)


def test_a_formation_that_never_formed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Vehicle 4 never came up and the log ends before the staging timeout: commands
    without members, so no run start; the separations of the three are measured."""
    folder = tmp_path / "flight"
    _record(folder, monkeypatch, 5.0, silent=(4,))
    metrics, _ = flight_metrics(read_flight(folder))
    assert metrics["formation_start_utc"] is None
    assert metrics["unavailable"]["sphere_radius_error_max"] == (
        "the formation never formed (no command with every sphere member)"
    )


def test_an_observed_flight_that_has_not_settled_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Emulated, the target observed from the start: the estimates of the run are usable,
    the formation is still on its way to the target when the log ends. The end-to-end
    settle time is null as "not settled", not as unknown for want of an estimate (a real
    flight's metrics said "no usable target estimate" with 900 confirmed ones in its log).
    Measured over a window before the first estimate, it is unknown and says why."""
    folder = tmp_path / "flight"
    _record(folder, monkeypatch, 20.0, truth=True, observe_from=0.0)
    flight = read_flight(folder)
    assert formation_start(flight) == T0 and flight.usable_estimates()
    metrics = _measured(folder, tmp_path)
    assert metrics["target_rmse"] == pytest.approx(0.2, abs=0.05)
    assert metrics["orbit_radius_error_mean_vs_estimate"] > CUED.metrics.orbit_tol
    assert metrics["settle_time_end_to_end"] is None and metrics["settled"] is False
    assert metrics["unavailable"] == {}
    late = [e for e in flight.usable_estimates() if e.t > T0 + 10.0]
    metrics, _ = flight_metrics(with_estimates(flight, late), duration=5.0)
    for key in ("target_rmse", "orbit_radius_error_mean_vs_estimate", "settle_time_end_to_end"):
        assert metrics[key] is None
        assert metrics["unavailable"][key] == "no usable target estimate during the run"
