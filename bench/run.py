"""Benchmarks of the foundation: law step time against swarm size, and paper scenarios.

Run with `make bench`. Prints the machine, then for N = 10, 100, 1000, 5000 the time of one
full per-drone law step (`velocity_command`: formation law, avoidance, envelope) with the
exact O(N^2) repulsion and with the k-d tree neighbour cut-off, and for each paper scenario
the wall time of `swarm sim` (simulation only, and metrics + figure). Ratios are taken
against baselines measured in the same run. Single-threaded: BLAS threads are pinned to 1.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import dataclasses  # noqa: E402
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
from vehicle_link.laws.command_law import velocity_command  # noqa: E402
from vehicle_link.mission.loader import builtin_names, load_scenario  # noqa: E402

SIZES = (10, 100, 1000, 5000)
EXACT_LIMIT = 1000  # the exact (N, N, 3) pair arrays beyond this take gigabytes
R_CUT = 10.0  # m, neighbour cut-off used for the cut-off rows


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
    print("\nlaw step (velocity_command, all N drones, one obstacle)")
    print(
        f"{'N':>6} {'exact ms':>10} {'cut-off ms':>11} {'exact/cut-off':>14} {'per drone us':>13}"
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
        repeat = 50 if n <= 1000 else 10
        t_cut = best_of(partial(velocity_command, p, centre, v_c, sphere, cut, turn), repeat)
        if n <= EXACT_LIMIT:
            step = partial(velocity_command, p, centre, v_c, sphere, laws, turn)
            t_exact = best_of(step, repeat)
            exact, ratio = f"{t_exact * 1e3:10.2f}", f"{t_exact / t_cut:14.2f}"
        else:
            exact, ratio = f"{'skipped':>10}", f"{'-':>14}"
        print(f"{n:>6} {exact} {t_cut * 1e3:11.2f} {ratio} {t_cut / n * 1e6:13.2f}")


def scenario_rows() -> None:
    print("\npaper scenarios (60 s simulated unless the file says otherwise)")
    print(f"{'scenario':>9} {'sim s':>7} {'x real time':>12} {'metrics+figure s':>17}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in builtin_names():
            scenario = load_scenario(name)
            start = time.perf_counter()
            traj = simulate(scenario, SimOptions())
            sim = time.perf_counter() - start
            start = time.perf_counter()
            metrics = compute_metrics(traj, scenario.metrics)
            render_run_figure(traj, metrics, Path(tmp) / f"{name}.png")
            post = time.perf_counter() - start
            print(f"{name:>9} {sim:7.2f} {traj.t[-1] / sim:12.1f} {post:17.2f}")


def main() -> None:
    print(f"machine: {machine()}")
    print("threads: BLAS pinned to 1; timings are medians of repeated runs")
    law_rows()
    scenario_rows()


if __name__ == "__main__":
    main()
