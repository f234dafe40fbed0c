"""`swarm up`: the whole system as child processes, the flight folder it leaves, `swarm
replay` and `swarm plot` on it, and the clean stop on a crashed child or Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from gcs.flight import read_flight
from gcs.up_command import DEGRADED
from tests.procs import Child, swarm
from vehicle_link.laws.formation import thomson_ratio
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(240)
#: The keys `swarm sim` writes to metrics.json.
SIM_KEYS = {
    "scenario", "n_vehicles", "orbit_radius_error_mean", "orbit_radius_error_max",
    "sphere_radius_error_max", "sphere_radius_error_max_per_drone", "thomson_energy_ratio",
    "thomson_energy_ratio_max_settled", "min_separation", "setpoint_clips",
    "setpoint_clips_by_stage", "settle_time", "settled", "duration", "min_obstacle_clearance",
    "min_ellipse_radius", "seed",
}  # fmt: skip


def _children_of(pid: int) -> set[int]:
    """Direct child processes of pid (Linux /proc)."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out.update(int(x) for x in text)
    return out


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        alive.add(pid)
    return alive


def _run(*args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        swarm(*args), check=False, capture_output=True, text=True, timeout=timeout
    )


def _flight_folder(child: Child) -> Path:
    line = child.wait_for_match(r"flight folder \S+;", 60, stream="stderr")
    return Path(line.split("flight folder ", 1)[1].split(";", 1)[0])


def _recomputed(folder: Path) -> dict[str, float | None]:
    """The headline of a flight folder recomputed from its trajectories.npz by the
    documented rule, written out sample by sample (not gcs.metrics' vectorised code)."""
    data = np.load(folder / "trajectories.npz")
    t, p, p_c, p_t = data["t"], data["p"], data["p_c"], data["p_t"]
    members = p[:, data["sphere"]]
    tol = load_scenario(folder / "scenario.toml").metrics
    orbit = np.abs(np.hypot(*(p_c[:, :2] - p_t[:, :2]).T) - float(data["r_d"]))
    sphere = np.abs(np.linalg.norm(members - p_c[:, None], axis=-1) - float(data["r_a"]))
    ratio = thomson_ratio(members, p_c)
    assert ratio is not None  # four members: tabulated
    inside = []
    for i in range(t.size):
        near = np.abs(t - t[i]) <= 0.5 + 1e-6  # the 1 s running mean
        inside.append(
            orbit[near].mean() <= tol.orbit_tol
            and (sphere[near].mean(axis=0) <= tol.sphere_tol).all()
            and ratio[near].mean() <= tol.ratio_tol
        )
    first = next(i for i in range(t.size + 1) if all(inside[i:]))
    settled = first < t.size and t[-1] - t[first] >= 0.2 * (t[-1] - t[0])
    start = first if settled else int(np.searchsorted(t, t[-1] - 0.2 * (t[-1] - t[0])))
    return {
        "settle_time": float(t[first]) if settled else None,
        "settled_part_start": float(t[start]),
        "orbit_radius_error_mean": float(orbit[start:].mean()),
        "orbit_radius_error_max": float(orbit[start:].max()),
        "sphere_radius_error_max": float(sphere[start:].max()),
        "thomson_energy_ratio": float(ratio[-1]),
    }


def test_up_flies_records_and_replays(tmp_path: Path) -> None:
    result = _run(  # at twice real time: the flight's numbers are the point, not its pace
        "up", "paper-1", "--duration", "25", "--speedup", "2", "--out", str(tmp_path),
        "--allow-degraded", timeout=200,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    metrics = json.loads(result.stdout)
    assert SIM_KEYS | {"target_rmse"} <= set(metrics)
    assert metrics["n_vehicles"] == 4
    assert metrics["target_rmse"] < 1.0
    assert metrics["orbit_radius_error_mean"] < 0.5
    (folder,) = tmp_path.iterdir()
    assert "figure: " in result.stderr and (folder / "figure.png").stat().st_size > 10_000
    assert json.loads((folder / "metrics.json").read_text()) == metrics
    for key, value in _recomputed(folder).items():  # the headline, from the run's own data
        assert metrics[key] == (None if value is None else pytest.approx(value, abs=1e-9)), key

    # the flight folder: bus log, ground truth, one tlog per vehicle, each process's log
    flight = read_flight(folder)
    assert set(flight.states) == {1, 2, 3, 4} and flight.commands and flight.observations
    assert flight.truth is not None
    for vid in range(1, 5):
        tlog = mavutil.mavlink_connection(str(folder / "tlogs" / f"vehicle-{vid}.tlog"))
        kinds = set()
        while (msg := tlog.recv_match()) is not None:
            kinds.add(msg.get_type())
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "SET_POSITION_TARGET_LOCAL_NED"} <= kinds
    assert {p.name for p in (folder / "logs").iterdir()} == {
        "gcs.log", "emulator.log", "agents.log"
    }  # fmt: skip

    # replay: the estimate recomputed from the logged observations, the metrics from the log
    replay = _run("replay", str(folder), timeout=60)
    assert replay.returncode == 0, replay.stderr
    replayed = json.loads(replay.stdout)
    assert replayed["estimate_replay_identical_fraction"] > 0.75  # the rest: see gcs.replay
    assert replayed["estimate_replay_max_difference"] < 0.3  # one update apart at most
    for key in ("orbit_radius_error_mean", "thomson_energy_ratio", "min_separation",
                "sphere_radius_error_max", "target_rmse"):  # fmt: skip
        assert replayed["relative_difference_to_run"][key] < 0.01, key

    plot = _run("plot", str(folder), "--out", str(tmp_path / "again.png"), timeout=60)
    assert plot.returncode == 0, plot.stderr
    assert (tmp_path / "again.png").stat().st_size > 10_000


@pytest.mark.parametrize("how", ["crashed child", "ctrl-c"])
def test_up_stops_every_child(tmp_path: Path, how: str) -> None:
    """A child killed mid-run is reported by name with its last lines (exit 1); Ctrl-C
    stops the run (exit 130). Either way no child outlives `swarm up`."""
    up = Child(swarm("up", "paper-1", "--duration", "60", "--out", str(tmp_path)))
    try:
        _flight_folder(up)
        children = _children_of(up.popen.pid)
        assert len(children) == 3
        if how == "ctrl-c":
            up.popen.send_signal(signal.SIGINT)
        else:
            agents = [
                pid for pid in children if b"agent" in Path(f"/proc/{pid}/cmdline").read_bytes()
            ]
            os.kill(agents[0], signal.SIGKILL)
        code = up.popen.wait(timeout=60)
    finally:
        up.stop()
        up.reap()
    if how == "ctrl-c":
        assert code == 130
    else:
        assert code == 1
        up.wait_for_match(r"agents exited with status -9; last lines of", 5, stream="stderr")
    assert not _alive(children)


#: Formation commands the ground station publishes while the agents' process is frozen
#: (at its 10 Hz: about 2 s, 100 control deadlines at paper-1's 50 Hz, 8 % of a 25 s run).
FROZEN_FOR = 20


def _commands_logged(folder: Path) -> int:
    text = (folder / "bus.jsonl").read_text(encoding="utf-8")
    return text.count('"type":"formation-command"')


def _wait_commands(folder: Path, count: int, timeout: float) -> None:
    """Until the bus log holds `count` formation commands (polled, bounded)."""
    deadline = time.monotonic() + timeout
    while _commands_logged(folder) < count:
        assert time.monotonic() < deadline, f"fewer than {count} commands in {timeout} s"
        threading.Event().wait(0.05)


def test_a_starved_run_says_it_fell_behind(tmp_path: Path) -> None:
    """The agents' process frozen in formation flight while the ground station goes on:
    the run is degraded (metrics.json, the console), `swarm up` exits DEGRADED, and the
    missed deadlines recomputed from the bus log's own states equal the metrics."""
    up = Child(swarm("up", "paper-1", "--duration", "25", "--out", str(tmp_path)))
    try:
        folder = _flight_folder(up)
        up.wait_for_match("formation formed", 120, stream="stderr")
        (agents,) = [
            pid
            for pid in _children_of(up.popen.pid)
            if b"agent" in Path(f"/proc/{pid}/cmdline").read_bytes()
        ]
        frozen_at = _commands_logged(folder)
        os.kill(agents, signal.SIGSTOP)
        try:
            _wait_commands(folder, frozen_at + FROZEN_FOR, 30)
        finally:
            os.kill(agents, signal.SIGCONT)
        code = up.popen.wait(timeout=120)
    finally:
        up.stop()
        up.reap()
    assert code == DEGRADED, up.tail()
    metrics = json.loads((folder / "metrics.json").read_text())
    degraded = [line for line in up.stderr if "swarm up: degraded run: " in line]
    assert degraded and len(degraded) == len(metrics["degraded"]), up.stderr[-10:]
    assert any("of its control deadlines" in reason for reason in metrics["degraded"])

    # recomputed from bus.jsonl alone: each vehicle's missed deadlines over the window
    start = metrics["trajectory_start_utc"]
    end = start + float(np.load(folder / "trajectories.npz")["t"][-1])
    rate = load_scenario(folder / "scenario.toml").formation.setpoint_rate
    states: dict[int, list[dict[str, float]]] = {}
    for line in (folder / "bus.jsonl").read_text().splitlines():
        record = json.loads(line)
        if record.get("type") == "state" and start <= record["msg"]["t"] <= end:
            states.setdefault(record["msg"]["id"], []).append(record["msg"])
    for vid, trail in states.items():
        missed = (trail[-1]["missed"] - trail[0]["missed"]) / ((end - start) * rate)
        timing = metrics["timing"]["per_vehicle"][str(vid)]
        assert timing["missed_fraction"] == pytest.approx(missed, rel=1e-9)
    assert (
        max(timing["missed_fraction"] for timing in metrics["timing"]["per_vehicle"].values())
        > 0.05
    )
