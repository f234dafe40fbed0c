"""`swarm up --speedup K`: the whole system (emulator, agents, ground station) on one clock
running K times the wall clock, on the same sockets and Zenoh. The sped-up flight is held to
the headless run of the same laws with the parity suite's bounds; its processes agree on the
time (every state reaches the ground station's recorder within a fraction of a second of
its own stamp, the emulator's simulated time keeps pace with the bus clock); and its agents
step at the setpoint rate of that clock, not of the wall."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.metrics import compute_metrics
from gcs.simulate import SimOptions, simulate
from tests.procs import swarm
from vehicle_link.mission.loader import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]
SPEEDUP = 2.0
DURATION = 30.0
SEED = 3


#: Clock seconds from the first state recorded in which the ground station is still starting:
#: it listens first, then imports the station and the tracker while what arrives waits.
STARTING = 3.0


def _lines(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()[1:]]


def state_lags(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """rx - t (s) of every state in a flight folder's bus log: how late the recorder (on the
    ground station's clock) heard what the agents stamped on theirs. Split into the states
    heard while the station was still STARTING, and all after."""
    states = [line for line in _lines(folder / "bus.jsonl") if line.get("type") == "state"]
    rx = np.array([line["rx"] for line in states])
    lag = rx - np.array([line["msg"]["t"] for line in states])
    starting = rx < rx[0] + STARTING
    return lag[starting], lag[~starting]


def test_a_sped_up_run_flies_as_the_headless_one(tmp_path: Path) -> None:
    scenario = load_scenario("paper-1")
    result = subprocess.run(
        swarm("up", "paper-1", "--speedup", str(SPEEDUP), "--duration", str(DURATION),
              "--seed", str(SEED), "--out", str(tmp_path), "--allow-degraded"),
        check=False, capture_output=True, text=True, timeout=200,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    flown = json.loads(result.stdout)
    (folder,) = tmp_path.iterdir()
    headless = compute_metrics(
        simulate(scenario, SimOptions(duration=DURATION, seed=SEED)), scenario.metrics
    )
    report = {k: (headless[k], flown[k]) for k in ("orbit_radius_error_mean",
              "thomson_energy_ratio", "min_separation")}  # fmt: skip
    report["timing"] = flown["timing"]
    print(report)
    assert abs(flown["orbit_radius_error_mean"] - headless["orbit_radius_error_mean"]) < 0.1
    assert abs(flown["thomson_energy_ratio"] - headless["thomson_energy_ratio"]) < 0.01
    assert abs(flown["min_separation"] - headless["min_separation"]) < 0.3

    # one clock: states stamped by the agents arrive at the recorder (the ground station's
    # clock) within a fraction of a second; clocks apart would drift by (K - 1) s a second.
    # What came while the station was starting waited for it, as long as its imports took on
    # the machine (measured: 0.97 and 1.73 clock s); the recorder stamps when it gets to a
    # sample, so that part says how busy the station was, not how far apart the clocks are.
    _, flying = state_lags(folder)
    assert len(flying) > 1000 and np.max(np.abs(flying)) < 0.5, np.max(np.abs(flying))
    truth = [line for line in _lines(folder / "truth.jsonl") if "utc" in line and "t" in line]
    sim = np.array([line["t"] for line in truth])
    utc = np.array([line["utc"] for line in truth])
    assert (sim[-1] - sim[0]) / (utc[-1] - utc[0]) == pytest.approx(1.0, abs=0.05)
    # and the agents step at the setpoint rate in that clock's seconds
    rate = scenario.formation.setpoint_rate
    steps = [v["steps_per_s"] for v in flown["timing"]["per_vehicle"].values()]
    assert len(steps) == scenario.n_vehicles and min(steps) > 0.5 * rate, steps
