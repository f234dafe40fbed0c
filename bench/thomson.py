"""Cost and accuracy of E_min(N), the minimum Thomson energy behind `thomson_ratio`.

Run: `.venv/bin/python -m bench.thomson [N ...]` (default the N whose minimum the unit tests
know, `tests.unit.test_thomson.KNOWN`).

For each N: the first (uncached) call of `thomson_min_energy(N)`, wall and CPU seconds,
and its relative error against the known minimum; baseline in the same run: the former
relaxation, 400 steps along the tangential Coulomb force (`coulomb_repulsion`, k_r = 1)
from the Fibonacci lattice with a geometrically shrinking step, its seconds and error.
The ratio is new / baseline seconds.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import numpy as np

from bench.common import machine_line
from tests.unit.test_thomson import KNOWN
from vehicle_link.laws import thomson
from vehicle_link.laws.formation import coulomb_repulsion

BASELINE_STEPS = 400


def baseline(n: int) -> float:
    """E of the former relaxation's arrangement of n charges."""
    u = thomson.fibonacci_sphere(n)
    h = math.sqrt(4.0 * math.pi / n)
    for it in range(BASELINE_STEPS):
        f = coulomb_repulsion(u, 1.0)
        f -= np.einsum("ij,ij->i", f, u)[:, None] * u
        f_max = float(np.sqrt(np.einsum("ij,ij->i", f, f)).max())
        u = u + (0.2 * h * 0.005 ** (it / BASELINE_STEPS)) * f / f_max
        u /= np.linalg.norm(u, axis=1)[:, None]
    return float(thomson.thomson_energy(u, np.zeros(3)))


def timed(fn: Callable[[int], float | None], n: int) -> tuple[float, float, float]:
    """(value, wall s, CPU s) of fn(n); NaN for None."""
    wall, cpu = time.perf_counter(), time.process_time()
    value = fn(n)
    elapsed = time.perf_counter() - wall, time.process_time() - cpu
    return (math.nan if value is None else value), *elapsed


def main(sizes: list[int]) -> None:
    print(machine_line())
    print(f"{'N':>4} {'E_min':>13} {'rel err':>9} {'wall s':>7} {'cpu s':>6}  "
          f"{'baseline':>9} {'wall s':>7}  {'ratio':>5}")  # fmt: skip
    for n in sizes:
        thomson.thomson_min_energy.cache_clear()
        thomson._arrangement.cache_clear()
        e_min, wall, cpu = timed(thomson.thomson_min_energy, n)
        e_base, base_wall, _ = timed(baseline, n)
        known = KNOWN.get(n, math.nan)
        print(
            f"{n:4d} {e_min:13.6f} {(e_min - known) / known:9.1e} {wall:7.2f} {cpu:6.2f}  "
            f"{(e_base - known) / known:9.1e} {base_wall:7.2f}  {wall / base_wall:5.1f}"
        )


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or sorted(KNOWN))
