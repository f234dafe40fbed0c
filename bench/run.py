"""Benchmarks of the foundation: law step time against swarm size, and `swarm sim` runs.

Run with `make bench`. Prints the machine, then:

* for N = 10, 100, 1000, 10 000 the time of one whole-swarm law step (`velocity_command`:
  formation law, avoidance, envelope) with the exact O(N^2) repulsion (up to 1000) and
  with the k-d tree neighbour cut-off, against the formation law alone at the same N (the
  baseline, measured alongside). The drones are placed at random near their sphere, at
  rest, with setpoints that nearly all need the separation stage: its worst case.
* for each paper scenario the wall time of `swarm sim` (the simulation, then metrics and
  figure) and its real-time factor, against the vehicle physics alone for the same steps.
* a large swarm built from paper-1 (N = 10 000 on their sphere, the repulsion cut off),
  flown headless from rest: real-time factor, and the law step once it has settled.

Single-threaded: BLAS threads are pinned to 1. CPU times (process time) are printed next to
wall times: the machine may be shared.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import dataclasses  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from gcs.figures import render_run_figure  # noqa: E402
from gcs.metrics import compute_metrics  # noqa: E402
from gcs.simulate import SimOptions, simulate  # noqa: E402
from sim_vehicle.dynamics import step as vehicle_step  # noqa: E402
from vehicle_link.laws.command_law import formation_velocity, velocity_command  # noqa: E402
from vehicle_link.mission.generate import rate_factor  # noqa: E402
from vehicle_link.mission.loader import builtin_names, load_scenario  # noqa: E402
from vehicle_link.mission.schema import Scenario, VehicleStart  # noqa: E402

SIZES = (10, 100, 1000, 10_000)
EXACT_LIMIT = 1000  # the exact O(N^2) sum beyond this takes seconds per step
R_CUT = 10.0  # m, neighbour cut-off used for the cut-off rows
SWARM = 10_000  # drones in the large headless run
SWARM_RATE = 20.0  # Hz, its setpoint rate (the schema's default)
SWARM_R_CUT = 3.0  # m, its repulsion cut-off: the nearest neighbours, about 2 m apart
SWARM_SECONDS = 10.0  # simulated


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}; {os.cpu_count()} logical cores; {platform.system()} {platform.release()}; "
        f"Python {platform.python_version()}; numpy {np.__version__}"
    )


def best_of(fn: Callable[[], object], repeat: int, budget: float = 3.0) -> float:
    """Median of `repeat` timings (s), fewer if the budget (s) runs out."""
    times: list[float] = []
    deadline = time.perf_counter() + budget
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
        if time.perf_counter() > deadline and len(times) >= 3:
            break
    return statistics.median(times)


def swarm_positions(n: int, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """N drones near a sphere sized for ~2 m spacing; returns (positions, r_a)."""
    r_a = max(2.0, 0.6 * np.sqrt(n))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return np.array([0.0, 0.0, 50.0]) + u * r_a * rng.uniform(0.9, 1.1, (n, 1)), r_a


def law_rows() -> None:
    base = load_scenario("paper-4")
    print("\nlaw step (velocity_command, all N drones, one obstacle), ms")
    print(
        f"{'N':>6} {'exact':>9} {'cut-off':>9} {'formation':>10} {'cut/formation':>14} "
        f"{'per drone us':>13}"
    )
    rng = np.random.default_rng(0)
    for n in SIZES:
        p, r_a = swarm_positions(n, rng)
        gains = dataclasses.replace(base.laws, r_a=r_a)
        laws = base.law_set()
        laws = dataclasses.replace(
            laws, gains=gains, envelope=dataclasses.replace(laws.envelope, altitude_ceiling=500.0)
        )
        cut = dataclasses.replace(laws, gains=dataclasses.replace(gains, r_cut=R_CUT))
        centre, v_c = np.array([0.0, 0.0, 50.0]), np.array([1.0, 0.5, 0.0])
        sphere = np.ones(n, dtype=bool)
        turn = np.zeros((n, len(laws.obstacles)), dtype=np.int8)
        repeat = 50 if n <= 1000 else 5
        t_cut = best_of(partial(velocity_command, p, centre, v_c, sphere, cut, turn), repeat)
        formation = partial(formation_velocity, p, centre, v_c, sphere, cut.gains)
        t_form = best_of(formation, repeat)
        exact = f"{'skipped':>9}"
        if n <= EXACT_LIMIT:
            t_exact = best_of(partial(velocity_command, p, centre, v_c, sphere, laws, turn), repeat)
            exact = f"{t_exact * 1e3:9.2f}"
        print(
            f"{n:>6} {exact} {t_cut * 1e3:9.2f} {t_form * 1e3:10.2f} {t_cut / t_form:14.2f} "
            f"{t_cut / n * 1e6:13.2f}"
        )


def physics_alone(scenario: Scenario, steps: int) -> float:
    """Wall time (s) of `steps` vehicle physics steps of the scenario's drones, at rest."""
    p = scenario.start_positions()
    v, a = np.zeros_like(p), np.zeros_like(p)
    start = time.perf_counter()
    for _ in range(steps):
        p, v, a = vehicle_step(p, v, a, v, scenario.vehicle, 0.02, scenario.terrain_height)
    return time.perf_counter() - start


def scenario_rows() -> None:
    print("\npaper scenarios: `swarm sim` (60 s simulated unless the file says otherwise)")
    header = ("scenario", "sim s", "cpu s", "x real time", "physics s", "sim/physics", "post s")
    print(
        f"{header[0]:>9} {header[1]:>7} {header[2]:>7} {header[3]:>12} {header[4]:>10} "
        f"{header[5]:>12} {header[6]:>7}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for name in builtin_names():
            scenario = load_scenario(name)
            start, cpu = time.perf_counter(), time.process_time()
            traj = simulate(scenario, SimOptions())
            sim, cpu = time.perf_counter() - start, time.process_time() - cpu
            physics = physics_alone(scenario, len(traj.t) - 1)
            start = time.perf_counter()
            metrics = compute_metrics(traj, scenario.metrics)
            render_run_figure(traj, metrics, Path(tmp) / f"{name}.png")
            post = time.perf_counter() - start
            print(
                f"{name:>9} {sim:7.2f} {cpu:7.2f} {traj.t[-1] / sim:12.1f} {physics:10.2f} "
                f"{sim / physics:12.1f} {post:7.2f}"
            )


def large_swarm(n: int, rate: float, r_cut: float) -> Scenario:
    """paper-1 with n drones on its sphere (a Fibonacci lattice, about 2 m apart), the
    sphere gain scaled to keep the paper's radial stiffness (fitted to the rate), the
    repulsion cut off at r_cut m and weakened for so many neighbours, the formation and
    its altitude band lifted clear of the ground."""
    base = load_scenario("paper-1")
    r_a = math.sqrt(n / math.pi)
    altitude = r_a + 10.0
    k = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1.0 - 2.0 * k / n), math.pi * (1.0 + math.sqrt(5.0)) * k
    unit = np.column_stack(
        [np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)]
    )
    starts = unit * r_a + [0.0, 0.0, altitude]
    stiffness = base.laws.radial_stiffness * rate_factor(base.formation.setpoint_rate, rate)
    return dataclasses.replace(
        base,
        name=f"paper-1 x {n}",
        vehicles=tuple(VehicleStart((float(x), float(y), float(z))) for x, y, z in starts),
        laws=dataclasses.replace(
            base.laws, r_a=r_a, k_s=stiffness / (2.0 * r_a**2), k_r=0.1 * base.laws.k_r, r_cut=r_cut
        ),
        formation=dataclasses.replace(
            base.formation, centre_start=(0.0, 0.0, altitude), setpoint_rate=rate
        ),
        guidance=dataclasses.replace(base.guidance, altitude=altitude),
        envelope=dataclasses.replace(base.envelope, altitude_ceiling=2.0 * altitude + 20.0),
    )


def large_swarm_row() -> None:
    scenario = large_swarm(SWARM, SWARM_RATE, SWARM_R_CUT)
    print(
        f"\nlarge swarm headless: {scenario.name} drones, {SWARM_RATE:g} Hz setpoints, "
        f"repulsion cut off at {SWARM_R_CUT:g} m, {SWARM_SECONDS:g} s from rest"
    )
    start, cpu = time.perf_counter(), time.process_time()
    traj = simulate(scenario, SimOptions(duration=SWARM_SECONDS))
    sim, cpu = time.perf_counter() - start, time.process_time() - cpu
    laws, sphere = scenario.law_set(), scenario.sphere_members()
    turn = np.zeros((SWARM, 0), dtype=np.int8)
    p, v, centre = traj.p[-1], traj.v[-1], traj.p_c[-1]
    settled = best_of(partial(velocity_command, p, centre, v[0], sphere, laws, turn, None, v), 5)
    formation = best_of(partial(formation_velocity, p, centre, v[0], sphere, laws.gains), 5)
    print(
        f"{'sim s':>7} {'cpu s':>7} {'x real time':>12} {'settled step ms':>16} "
        f"{'formation ms':>13}"
    )
    print(
        f"{sim:7.2f} {cpu:7.2f} {traj.t[-1] / sim:12.2f} {settled * 1e3:16.2f} "
        f"{formation * 1e3:13.2f}"
    )
    print(f"real time needs a law step and its physics within {1e3 / SWARM_RATE:g} ms")


def main() -> None:
    one, five, _ = os.getloadavg()
    print(f"machine: {machine()}; load average {one:.2f} {five:.2f} at start")
    print("threads: BLAS pinned to 1; timings are medians of repeated runs")
    law_rows()
    scenario_rows()
    large_swarm_row()


if __name__ == "__main__":
    main()
