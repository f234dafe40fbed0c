"""Parity: each reference scenario flown end to end (`swarm up`: emulator, agents and ground
station as processes on real MAVLink and Zenoh) against the headless run of the same laws
(`swarm sim`, same seed), with issue #6's bounds.

The headless run steers around the true target; the networked one around its estimate from
noisy cameras. The orbit error is therefore compared around what each run steered by (the
estimate, `orbit_radius_error_mean_vs_estimate`); the error around the truth adds the
estimate's own error, reported as target_rmse. Both runs start alike: the networked agents
fly to their start positions first and the formation and the target start once they are
there. What remains is the transport and loop delay (bench/latency.py measures it).

Each flight is also replayed (`swarm replay`): every metric equals the live one, and so do
the metrics over the shorter windows of REPLAY_WINDOWS (what `--duration` of that many
seconds measures)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from gcs.flight import flight_metrics, read_flight, with_estimates
from gcs.metrics import compute_metrics
from gcs.replay import compare, replay_estimates
from gcs.simulate import SimOptions, simulate
from tests.procs import swarm
from vehicle_link.mission.loader import load_scenario, scenario_source, with_defaults
from vehicle_link.mission.schema import Scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
SEED = 3
#: Seconds flown where the scenario's 60 s are more than the comparison needs (both runs
#: settle within 10 s without obstacles; CI time is counted).
DURATION = {"paper-1": 30.0, "paper-2": 40.0}
#: The clock rate each scenario is flown at (`swarm up --speedup`): paper-1 and paper-2 at
#: real time, the suite's real-time truth of the parity bounds; the obstacle scenarios, whose
#: 60 s are the suite's longest emulated flights, at x2 (one clock for every process).
SPEEDUP = {"paper-3": 2.0, "paper-4": 2.0}
#: Windows (s) over which replay and live metrics are compared, where a flight lasts them.
REPLAY_WINDOWS = (25.0, 40.0, 60.0)


def _replay_equals_live(folder: Path, flown: float) -> None:
    """`swarm replay` gives the run's own metrics, to the last digit, over its window and
    over every shorter one of REPLAY_WINDOWS."""
    result = subprocess.run(
        swarm("replay", str(folder)), check=False, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr[-2000:]
    replayed = json.loads(result.stdout)
    assert replayed["estimate_replay_identical_fraction"] == 1.0
    differ = {k: v for k, v in replayed["relative_difference_to_run"].items() if v != 0.0}
    assert not differ, differ
    flight = read_flight(folder)
    again = with_estimates(flight, replay_estimates(flight))
    for window in (w for w in REPLAY_WINDOWS if w < flown):
        live, replay = flight_metrics(flight, window)[0], flight_metrics(again, window)[0]
        differ = {k: v for k, v in compare(live, replay).items() if v != 0.0}
        assert not differ, (window, differ)


@pytest.mark.parametrize("name", ["paper-1", "paper-2", "paper-3", "paper-4"])
def test_end_to_end_matches_headless(name: str, tmp_path: Path) -> None:
    scenario = load_scenario(name)
    duration = DURATION.get(name, scenario.duration)
    headless = compute_metrics(
        simulate(scenario, SimOptions(duration=duration, seed=SEED)), scenario.metrics
    )
    result = subprocess.run(
        swarm("up", name, "--seed", str(SEED), "--duration", str(duration), "--out", str(tmp_path),
              "--speedup", str(SPEEDUP.get(name, 1.0)), "--allow-degraded"),
        check=False, capture_output=True, text=True, timeout=280,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    flown = json.loads(result.stdout)
    (folder,) = tmp_path.iterdir()
    _replay_equals_live(folder, duration)
    headless["orbit_radius_error_mean_vs_estimate"] = headless["orbit_radius_error_mean"]
    table = {
        key: (headless[key], flown[key])
        for key in (
            "orbit_radius_error_mean", "thomson_energy_ratio", "min_separation",
            "orbit_radius_error_mean_vs_estimate",
            "min_obstacle_clearance", "min_ellipse_radius", "settle_time",
        )
    } | {
        "settle_time_end_to_end": (None, flown["settle_time_end_to_end"]),
        "target_rmse": (None, flown["target_rmse"]),
    }  # fmt: skip
    report = f"{name} (headless, end to end): {table}; fell behind: {flown['degraded']}"
    print(report)
    assert abs(flown["orbit_radius_error_mean"] - headless["orbit_radius_error_mean"]) < 0.1, report
    assert abs(flown["thomson_energy_ratio"] - headless["thomson_energy_ratio"]) < 0.01, report
    assert abs(flown["min_separation"] - headless["min_separation"]) < 0.3, report
    # the foundation's bounds, end to end (the orbit error's twice as loose, issue #5)
    if scenario.obstacles:
        assert headless["min_obstacle_clearance"] > 0 and flown["min_obstacle_clearance"] > 0
        assert flown["min_separation"] > scenario.envelope.min_separation, report
        assert flown["thomson_energy_ratio"] <= 1.01, report
    else:
        assert flown["thomson_energy_ratio"] <= 1.001, report
        assert flown["orbit_radius_error_mean"] <= 0.1, report
        settle = flown["settle_time_end_to_end"]
        assert settle is not None and settle <= 20.0, report


def test_the_repulsion_cut_off_is_flown_as_simulated(tmp_path: Path) -> None:
    """`[laws] r_cut` reaches the agents (the formation command carries it): paper-1 with a
    cut-off of 2.5 m stops spreading once the pairs are about that far apart, a Thomson
    ratio of 1.04 headless against 1.000 with the exact sum. Where it stops depends on the
    path and the machine's timing (flown 1.030, 1.059, 1.063, and 1.079 on a loaded
    machine), so the flight is held to the headless run within 0.05 and must stand clear
    of what the exact sum flies: paper-1 flown with it ends within 0.001 of the exact sum
    (the bound above), so 0.01 above it is ten times that and only the cut-off gets
    there."""
    text = with_defaults(scenario_source("paper-1")[0], {"laws": {"r_cut": 2.5}})
    mission = tmp_path / "paper-1-r-cut.toml"
    mission.write_text(text, encoding="utf-8")
    duration = DURATION["paper-1"]

    def headless(scenario: Scenario) -> float:
        run = simulate(scenario, SimOptions(duration=duration, seed=SEED))
        return float(compute_metrics(run, scenario.metrics)["thomson_energy_ratio"])

    cut, exact = headless(load_scenario(mission)), headless(load_scenario("paper-1"))
    out = tmp_path / "out"
    result = subprocess.run(
        swarm("up", str(mission), "--seed", str(SEED), "--duration", str(duration),
              "--out", str(out), "--allow-degraded"),
        check=False, capture_output=True, text=True, timeout=280,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    flown = json.loads(result.stdout)["thomson_energy_ratio"]
    report = f"Thomson ratio: flown {flown:.4f}, headless {cut:.4f} (exact sum {exact:.4f})"
    print(report)
    assert cut - exact > 0.03, report  # the cut-off shows
    assert abs(flown - cut) < 0.05 and flown - exact > 0.01, report
