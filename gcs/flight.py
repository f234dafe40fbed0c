"""A flown run as data: its bus messages (read from the flight folder's log, or collected
live by `swarm up`), its ground truth, and the trajectory and metrics computed from them.

Times are bus-clock UTC seconds. The run's t = 0 is the first formation command whose member
list holds every sphere member of the scenario (the ground station starts the formation once
every vehicle is at its start position), or the moment the targets started if the emulator
held them until then (as `swarm up` has it, so that t = 0 means "drones at their start
positions, target at its start" as in a headless run); metrics cover `duration` seconds from
there (default: the scenario's). Vehicle positions are the ones the agents published
(VehicleState, as in a real flight); the target is the ground truth when the run was
emulated, else the fused estimate.
"""

from __future__ import annotations

import typing
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.keeping_up import timing_metrics
from gcs.metrics import (
    as_number,
    compute_metrics,
    error_traces,
    settle_index,
    settled_part,
    traces_known,
)
from gcs.recording import BUS_LOG, SCENARIO_FILE, TRUTH_LOG
from gcs.trajectories import Trajectory
from vehicle_link.bus.schema import (
    ActionRequest,
    FormationCommand,
    Message,
    Observation,
    StatusEvent,
    TargetEstimate,
    VehicleState,
)
from vehicle_link.flight_log import FlightLogError, read_jsonl
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import MetricsConfig, Scenario
from vehicle_link.records import RecordError, build_record

Array = NDArray[np.float64]
#: Track statuses whose estimates guidance follows (the ground station's `usable`).
USABLE_TRACK = ("confirmed", "coasting")
#: Sample period (s) of the trajectory built from a flight (the agents publish at >= 20 Hz).
SAMPLE_PERIOD = 0.05
#: How many times wider than the scenario's the settling bands of a flown run are (the
#: end-to-end allowance for the orbit error, applied to every band).
END_TO_END_BANDS = 2.0
#: The metrics that need the target's position, a formed formation (its centre) and every
#: vehicle's states, and those around the estimate (flights with a truth log).
_ORBIT_KEYS = ("orbit_radius_error_mean", "orbit_radius_error_max", "settle_time", "settled")
_SPHERE_KEYS = (
    "sphere_radius_error_max", "sphere_radius_error_max_per_drone", "thomson_energy_ratio",
    "thomson_energy_ratio_max_settled", "settle_time", "settled",
)  # fmt: skip
_OBSTACLE_KEYS = ("min_obstacle_clearance", "min_ellipse_radius")
_VS_ESTIMATE_KEYS = (
    "orbit_radius_error_mean_vs_estimate", "orbit_radius_error_max_vs_estimate",
    "settle_time_end_to_end", "settled_part_start_end_to_end",
)  # fmt: skip
_KINDS: dict[str, type[Any]] = {
    k.TYPE: k for k in (VehicleState, Observation, FormationCommand, TargetEstimate, StatusEvent)
}


@dataclass(frozen=True)
class Truth:
    """Emulated ground truth: frame times utc (K,) s; target 0 position and velocity (K, 3);
    targets_start: bus time the targets started moving, if the emulator held them."""

    utc: Array
    target_p: Array
    target_v: Array
    targets_start: float | None = None

    def target_at(self, utc: Array) -> tuple[Array, Array]:
        """Target position and velocity (T, 3) interpolated at bus times utc (T,)."""
        p = np.column_stack([np.interp(utc, self.utc, self.target_p[:, i]) for i in range(3)])
        v = np.column_stack([np.interp(utc, self.utc, self.target_v[:, i]) for i in range(3)])
        return p, v


@dataclass
class Flight:
    """The messages of one run, each list in arrival order."""

    scenario: Scenario
    states: dict[int, list[VehicleState]] = field(default_factory=dict)
    commands: list[FormationCommand] = field(default_factory=list)
    estimates: list[TargetEstimate] = field(default_factory=list)
    observations: list[tuple[float, Observation]] = field(default_factory=list)  # (rx, obs)
    events: list[StatusEvent] = field(default_factory=list)
    drops: Counter[str] = field(default_factory=Counter)
    truth: Truth | None = None

    def usable_estimates(self) -> list[TargetEstimate]:
        """The estimates guidance could follow (a lost track's are published too)."""
        return [e for e in self.estimates if e.status in USABLE_TRACK]

    def published(self) -> dict[int, list[tuple[float, int]]]:
        """Vehicle id -> (t, seq) of every message its agent published that was received:
        states, observations and status events (one sequence per agent)."""
        out: dict[int, list[tuple[float, int]]] = {}
        for vid, trail in self.states.items():
            out.setdefault(vid, []).extend((s.t, s.seq) for s in trail)
        for _, obs in self.observations:
            out.setdefault(obs.observer, []).append((obs.t, obs.seq))
        for event in self.events:
            out.setdefault(event.id, []).append((event.t, event.seq))
        return out

    def add(self, rx: float, message: Message) -> None:
        """File one message received at bus time rx."""
        if isinstance(message, VehicleState):
            self.states.setdefault(message.id, []).append(message)
        elif isinstance(message, FormationCommand):
            self.commands.append(message)
        elif isinstance(message, TargetEstimate):
            self.estimates.append(message)
        elif isinstance(message, Observation):
            self.observations.append((rx, message))
        elif isinstance(message, StatusEvent):
            self.events.append(message)
        elif not isinstance(message, ActionRequest):
            raise TypeError(f"not a bus message: {message!r}")


def read_truth(path: Path) -> Truth | None:
    """The truth log of an emulated run (None if the run had none)."""
    if not path.exists():
        return None
    lines, _ = read_jsonl(path)
    frames = [line for line in lines if "utc" in line and line.get("targets")]
    starts = [line["utc"] for line in lines if line.get("event") == "targets-start"]
    if not frames:
        return None
    try:
        return Truth(
            utc=np.array([f["utc"] for f in frames], dtype=float),
            target_p=np.array([f["targets"][0] for f in frames], dtype=float),
            target_v=np.array([f["targets_v"][0] for f in frames], dtype=float),
            targets_start=float(starts[0]) if starts else None,
        )
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise FlightLogError(f"{path}: malformed truth frame ({exc})") from None


def read_flight(folder: Path) -> Flight:
    """A flight folder's scenario, bus log and truth (FlightLogError / FileError)."""
    if not (folder / BUS_LOG).exists():
        raise FlightLogError(f"{folder}: not a flight folder (no {BUS_LOG})")
    flight = Flight(scenario=load_scenario(folder / SCENARIO_FILE))
    lines, skipped = read_jsonl(folder / BUS_LOG)
    if skipped:
        flight.drops["log: cut line"] += skipped
    for number, line in enumerate(lines, start=1):
        if "dropped" in line:
            flight.drops[str(line["dropped"])] += 1
        kind = _KINDS.get(str(line.get("type")))
        if kind is None or not isinstance(line.get("msg"), dict):
            continue
        try:
            message = typing.cast(Message, build_record(kind, line["msg"], strict=False))
        except RecordError as exc:
            raise FlightLogError(f"{folder / BUS_LOG}:{number}: {exc.key}: {exc.reason}") from None
        rx = line.get("rx")
        flight.add(float(rx) if isinstance(rx, int | float) else message.t, message)
    flight.truth = read_truth(folder / TRUTH_LOG)
    return flight


def _leader_id(scenario: Scenario) -> int | None:
    return scenario.formation.leader + 1 if scenario.formation.mode == "leader" else None


def formation_start(flight: Flight) -> float | None:
    """Bus time of the first command with every sphere member in the formation."""
    s = flight.scenario
    expected = {i + 1 for i in np.flatnonzero(s.sphere_members())}
    for command in flight.commands:
        if expected <= set(command.members):
            return command.t
    return None


def run_start(flight: Flight) -> float | None:
    """The run's t = 0 (bus time): the formation formed and, when the emulator held the
    targets until the vehicles were at their start positions, the targets started."""
    formed = formation_start(flight)
    if formed is None or flight.truth is None or flight.truth.targets_start is None:
        return formed
    return max(formed, flight.truth.targets_start)


def _series(times: Array, values: Array, at: Array, outside: float | None = None) -> Array:
    """values (K, D) at times (K,), linearly interpolated at `at` (T,) -> (T, D); before
    the first and after the last sample the end values, or `outside` if given."""
    return np.column_stack(
        [np.interp(at, times, values[:, i], outside, outside) for i in range(values.shape[1])]
    )


def _unknown(size: int) -> Array:
    """A (size, 3) series of a quantity the log does not have."""
    return np.full((size, 3), np.nan)


def target_source(flight: Flight) -> str | None:
    """Where the target comes from: "truth" (emulated), "estimate", None (neither)."""
    if flight.truth is not None:
        return "truth"
    return "estimate" if flight.usable_estimates() else None


def _target_track(flight: Flight, at: Array) -> tuple[Array, Array]:
    """The target's position and velocity (T, 3) at bus times at (T,), from the truth, else
    from the usable estimates (z = 0); NaN if the flight has neither."""
    if flight.truth is not None:
        return flight.truth.target_at(at)
    usable = flight.usable_estimates()
    if not usable:
        return _unknown(at.size), _unknown(at.size)
    est_t = np.array([e.t for e in usable])
    x = np.array([e.x for e in usable])
    zeros = np.zeros(at.size)
    p_t = np.column_stack([_series(est_t, x[:, :2], at), zeros])
    return p_t, np.column_stack([_series(est_t, x[:, 2:], at), zeros])


def flight_trajectory(flight: Flight, duration: float | None = None) -> tuple[Trajectory, float]:
    """The run as a Trajectory sampled every SAMPLE_PERIOD s from its start, and that start
    (bus time): the run start, or, when the log has none (no formation formed, or the log
    ends before the run started), the time from which every vehicle heard from had
    reported. It ends `duration` s later (default: the scenario's) or where the commands or
    a vehicle's states end. What the log lacks is NaN: the target without truth and
    estimates, the centre without a formation, the vehicles that sent no state (outside
    their first and last). Raises ValueError if none did."""
    s = flight.scenario
    heard = [states for states in flight.states.values() if states]
    if not heard:
        raise ValueError("no vehicle state in the log")
    ends = [states[-1].t for states in heard]
    if flight.commands:
        ends.append(flight.commands[-1].t)
    last = min(ends)
    t0 = run_start(flight)
    formed = t0 is not None and t0 <= last
    if t0 is None or not formed:
        t0 = max(states[0].t for states in heard)
    end = max(min(t0 + (duration if duration is not None else s.duration), last), t0)
    steps = np.arange(int((end - t0) / SAMPLE_PERIOD + 1e-6) + 1, dtype=float)
    grid: Array = t0 + SAMPLE_PERIOD * steps
    p = np.full((grid.size, s.n_vehicles, 3), np.nan)
    v = np.full_like(p, np.nan)
    for vid, states in flight.states.items():
        if states and 1 <= vid <= s.n_vehicles:
            times = np.array([x.t for x in states])
            p[:, vid - 1] = _series(times, np.array([x.p for x in states]), grid, np.nan)
            v[:, vid - 1] = _series(times, np.array([x.v for x in states]), grid, np.nan)
    p_c = _unknown(grid.size)
    if formed:
        cmd_t = np.array([c.t for c in flight.commands])
        p_c = _series(cmd_t, np.array([c.centre for c in flight.commands]), grid, np.nan)
    p_t, v_t = _target_track(flight, grid)
    obstacles = s.obstacle_set()
    trajectory = Trajectory(
        t=grid - t0,
        p=p,
        v=v,
        v_cmd=np.full_like(p, np.nan),  # the setpoints live in the tlogs, not on the bus
        p_c=p_c,
        p_t=p_t,
        v_t=v_t,
        sphere=s.sphere_members(),
        clips=np.zeros((grid.size, s.n_vehicles), dtype=np.int64),
        obstacle_centres=obstacles.centres,
        obstacle_half_extents=obstacles.half_extents,
        r_a=s.laws.r_a,
        r_d=s.guidance.r_d,
        margin=s.avoidance.margin,
        scenario=s.name,
    )
    return trajectory, t0


def run_estimates(flight: Flight, start: float, end: float) -> list[TargetEstimate]:
    """The usable estimates published in [start, end] (bus s): the run's."""
    return [e for e in flight.usable_estimates() if start <= e.t <= end]


def target_rmse(flight: Flight, start: float, end: float) -> float | None:
    """RMS horizontal error (m) of the published estimates against the truth in [start, end]."""
    if flight.truth is None:
        return None
    chosen = run_estimates(flight, start, end)
    if not chosen:
        return None
    at = np.array([e.t for e in chosen])
    truth, _ = flight.truth.target_at(at)
    err = np.array([e.x[:2] for e in chosen]) - truth[:, :2]
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def end_to_end_bands(tol: MetricsConfig) -> MetricsConfig:
    """The settling bands of a flown run: each of the scenario's END_TO_END_BANDS times as
    wide (orbit and sphere errors, the Thomson ratio's excess over 1)."""
    k = END_TO_END_BANDS
    return replace(
        tol, orbit_tol=k * tol.orbit_tol, sphere_tol=k * tol.sphere_tol,
        ratio_tol=1.0 + k * (tol.ratio_tol - 1.0),
    )  # fmt: skip


def _why_not_formed(flight: Flight) -> str:
    if not flight.commands:
        return "no formation command in the log"
    if run_start(flight) is None:
        return "the formation never formed (no command with every sphere member)"
    return "the log ends before the run started"


def _causes(flight: Flight, formed: bool, estimated: bool) -> list[tuple[str, tuple[str, ...]]]:
    """What the flight lacks, each with the metrics it leaves unmeasured (estimated: the
    run has usable estimates, `run_estimates`)."""
    causes: list[tuple[str, tuple[str, ...]]] = []
    if target_source(flight) is None:
        causes.append(("no target position: no truth log and no usable estimate", _ORBIT_KEYS))
    if not formed:
        keys: tuple[str, ...] = (
            *_ORBIT_KEYS,
            *_SPHERE_KEYS,
            *_VS_ESTIMATE_KEYS,
            "formation_start_utc",
        )
        causes.append((_why_not_formed(flight), keys))
    s = flight.scenario
    silent = [vid for vid in range(1, s.n_vehicles + 1) if not flight.states.get(vid)]
    if silent:
        member = any(s.sphere_members()[vid - 1] for vid in silent)
        keys = (
            "min_separation",
            *(_OBSTACLE_KEYS if s.obstacles else ()),
            *((*_SPHERE_KEYS, *_VS_ESTIMATE_KEYS) if member else ()),
        )
        causes.append((f"no state from vehicle(s) {silent}", keys))
    if flight.truth is None:
        causes.append(("no truth log (the run was not emulated)", ("target_rmse",)))
    if not estimated:
        causes.append(
            ("no usable target estimate during the run", ("target_rmse", *_VS_ESTIMATE_KEYS))
        )
    return causes


def _unavailable(
    metrics: dict[str, Any], causes: list[tuple[str, tuple[str, ...]]]
) -> dict[str, str]:
    """metric -> why it is null (or, for a list, has nulls): the first cause that needs it."""
    out: dict[str, str] = {}
    for reason, keys in causes:
        for key in keys:
            value = metrics.get(key)
            if key in metrics and (value is None or (isinstance(value, list) and None in value)):
                out.setdefault(key, reason)
    return out


def flight_metrics(
    flight: Flight, duration: float | None = None
) -> tuple[dict[str, Any], Trajectory]:
    """The metrics of `swarm sim` (gcs.metrics) for a flight, plus target_rmse (m), the
    orbit errors around the estimated target (what the formation steers by; the plain ones
    are around the truth when emulated) and the settle time around it (gcs.metrics' rule in
    the end-to-end bands, `end_to_end_bands`: the estimate moves with its noise and the laws
    act on 20-50 ms old states), those orbit errors taken over the settled part that settle
    time starts (`settled_part_start_end_to_end`, s), the bus drop counts, the
    run start and the trajectory's t = 0 (bus UTC s), whether the run kept up over the
    trajectory's span (`timing`, and `degraded`: its reasons, empty when it kept up,
    gcs.keeping_up); and the trajectory behind them. A
    metric the flight lacks an input for is null, `unavailable` says why (metric -> reason;
    a settle time is then unknown; null without a reason, it is "not settled")."""
    trajectory, t0 = flight_trajectory(flight, duration)
    formed = run_start(flight) == t0  # else flight_trajectory fell back to the first states
    metrics = compute_metrics(trajectory, flight.scenario.metrics)
    end = t0 + float(trajectory.t[-1])
    estimated = bool(run_estimates(flight, t0, end))
    if flight.truth is not None and not estimated:
        metrics.update(dict.fromkeys(_VS_ESTIMATE_KEYS))
    elif flight.truth is not None:  # the orbit the swarm flew, around what it believed
        usable = flight.usable_estimates()  # the target was (interpolated from every one)
        est_t = np.array([e.t for e in usable])
        x = np.array([e.x for e in usable])
        at = trajectory.t + t0
        believed = replace(
            trajectory, p_t=np.column_stack([_series(est_t, x[:, :2], at), trajectory.p_t[:, 2]])
        )
        traces = error_traces(believed)
        bands = end_to_end_bands(flight.scenario.metrics)
        settled = settle_index(believed.t, traces, bands) if traces_known(traces) else None
        part = settled_part(believed.t, settled)
        metrics["orbit_radius_error_mean_vs_estimate"] = as_number(np.mean(traces.orbit[part]))
        metrics["orbit_radius_error_max_vs_estimate"] = as_number(np.max(traces.orbit[part]))
        metrics["settle_time_end_to_end"] = None if settled is None else float(believed.t[settled])
        metrics["settled_part_start_end_to_end"] = float(believed.t[part][0])
    metrics.update(
        setpoint_clips=None,  # counted by each agent, not published on the bus
        setpoint_clips_by_stage=None,
        target_rmse=target_rmse(flight, t0, end),
        target_source=target_source(flight),
        bus_drops=dict(flight.drops),
        formation_start_utc=t0 if formed else None,
        trajectory_start_utc=t0,
    )
    rate = flight.scenario.formation.setpoint_rate
    metrics["timing"] = timing_metrics(
        flight.states, flight.published(), flight.commands, t0, end, rate
    )
    metrics["degraded"] = metrics["timing"]["degraded"]
    metrics["unavailable"] = _unavailable(metrics, _causes(flight, formed, estimated))
    return metrics, trajectory


def with_estimates(flight: Flight, estimates: list[TargetEstimate]) -> Flight:
    """The same flight with other estimates (a replay's)."""
    return replace(flight, estimates=estimates)
