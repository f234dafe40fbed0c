"""Agent control step cost against the number of neighbours (issue #4 benchmark).

Run: `.venv/bin/python bench/agent_step.py`. One `formation_setpoint` call for an agent
with 5, 50 and 500 fresh neighbours; prints the machine and the median time per step, and
the step rate one core sustains, against the 20 Hz floor rate of the control loop. Then,
for a process hosting all N agents of a swarm: the N one-row laws (`velocity_command_row`,
what each agent computes) against one whole-swarm call (`velocity_command`) giving the
same rows, both measured here.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import dataclasses  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402

import numpy as np  # noqa: E402

from vehicle_link.bus.schema import FormationCommand, VehicleState  # noqa: E402
from vehicle_link.control import ControlParams, OwnState, formation_setpoint  # noqa: E402
from vehicle_link.laws.command_law import (  # noqa: E402
    LawSet,
    velocity_command,
    velocity_command_row,
)
from vehicle_link.mission.loader import load_scenario  # noqa: E402


def median_time(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time (s) of `repeat` calls of fn()."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def every_row(p: np.ndarray, laws: LawSet, turn: np.ndarray, *centre: np.ndarray) -> None:
    """What N agents compute: each its own row of the swarm law."""
    p_c, v_c, a_c, u = centre
    for k in range(p.shape[0]):
        velocity_command_row(p, k, p_c, v_c, True, laws, turn[k : k + 1], a_c, u)


def hosted_rows() -> None:
    """All N agents of one process: N one-row laws against one whole-swarm law step."""
    scenario = load_scenario("paper-4")
    rng = np.random.default_rng(1)
    print("\nall N agents in one process: the N one-row laws vs one whole-swarm call")
    print(f"{'agents':>6} {'N rows ms':>10} {'swarm ms':>9} {'rows/swarm':>11}")
    for n in (5, 50, 500):
        r_a = max(2.0, 0.6 * np.sqrt(n))
        laws = scenario.law_set()
        laws = dataclasses.replace(laws, gains=dataclasses.replace(laws.gains, r_a=r_a))
        u = rng.normal(size=(n, 3))
        p = u / np.linalg.norm(u, axis=1, keepdims=True) * r_a + [0.0, 0.0, 20.0]
        v = rng.normal(size=(n, 3)) * 0.3 + [1.0, 0.0, 0.0]
        p_c, v_c, a_c = np.array([0.0, 0.0, 20.0]), np.array([1.0, 0.0, 0.0]), np.zeros(3)
        turn = np.zeros((n, len(laws.obstacles)), dtype=np.int8)
        sphere = np.ones(n, dtype=bool)
        repeat = 20 if n < 500 else 3
        t_rows = median_time(partial(every_row, p, laws, turn, p_c, v_c, a_c, v), repeat)
        swarm = partial(velocity_command, p, p_c, v_c, sphere, laws, turn, a_c, v)
        t_swarm = median_time(swarm, repeat)
        print(f"{n:>6} {t_rows * 1e3:10.2f} {t_swarm * 1e3:9.2f} {t_rows / t_swarm:11.1f}")


def main() -> None:
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}"
    )
    scenario = load_scenario("paper-4")
    params = ControlParams(envelope=scenario.envelope, avoidance=scenario.avoidance)
    rng = np.random.default_rng(0)
    print(f"{'neighbours':>10} {'step ms':>8} {'steps/s':>8} {'x 20 Hz':>8}")
    for n in (5, 50, 500):
        r_a = max(2.0, 0.6 * np.sqrt(n + 1))
        u = rng.normal(size=(n + 1, 3))
        u = u / np.linalg.norm(u, axis=1, keepdims=True) * r_a + [0.0, 0.0, 50.0]
        command = FormationCommand(
            t=100.0,
            seq=1,
            centre=(0.0, 0.0, 50.0),
            v_c=(1.0, 0.0, 0.0),
            a_c=(0.0, 0.0, 0.0),
            members=tuple(range(1, n + 2)),
            r_a=float(r_a),
            k_s=5.0,
            k_r=5.0,
            saturation=3.0,
            obstacles=((20.0, 6.0, 10.0, 3.0, 2.0, 10.0),),
        )
        neighbours = {
            i + 1: VehicleState(
                id=i + 1,
                t=100.0,
                seq=1,
                p=tuple(u[i]),
                v=(0.0, 0.0, 0.0),
                autopilot="px4",
                mode="OFFBOARD",
                armed=True,
                status="flying",
            )
            for i in range(1, n + 1)
        }
        own = OwnState(id=1, t=100.0, p=tuple(u[0]), v=(0.0, 0.0, 0.0))
        turn = np.zeros((1, 1), dtype=np.int8)
        times = []
        for _ in range(50 if n < 500 else 15):
            start = time.perf_counter()
            formation_setpoint(own, command, neighbours, params, turn)
            times.append(time.perf_counter() - start)
        step = statistics.median(times)
        print(f"{n:>10} {step * 1e3:8.2f} {1 / step:8.0f} {1 / step / 20:8.1f}")
    hosted_rows()


if __name__ == "__main__":
    main()
