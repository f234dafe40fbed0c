"""Start-up of the command line: wall time of `swarm --help`, of each subcommand's `--help`
(its module imported, nothing run) and what each imports of the heavy libraries.

Run with `.venv/bin/python -m bench.startup` (part of `make bench`). The baseline is a bare
`python -c pass` measured in the same run; each time is the median of REPEATS runs.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

from bench.common import machine_line
from gcs.cli import COMMANDS

REPEATS = 5
#: Libraries an agent or an emulator process must not need.
HEAVY = ("matplotlib", "scipy.stats", "estimator.tracker", "rich")


def wall(argv: list[str]) -> float:
    """Median wall time (s) of running argv REPEATS times."""
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        subprocess.run(argv, capture_output=True, check=False, timeout=60)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def heavy_imports(command: str) -> list[str]:
    """The HEAVY libraries `swarm COMMAND --help` imports."""
    probe = (
        "import sys\nfrom gcs.cli import main\n"
        f"try:\n    main([{command!r}, '--help'])\nexcept SystemExit:\n    pass\n"
        f"print(','.join(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr)"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=False, timeout=60
    )
    lines = done.stderr.strip().splitlines()
    return [m for m in lines[-1].split(",") if m] if lines else []


def main() -> None:
    print(machine_line())
    base = wall([sys.executable, "-c", "pass"])
    swarm = [sys.executable, "-m", "gcs.cli"]
    top = wall([*swarm, "--help"])
    print(f"python -c pass: {base * 1e3:7.1f} ms (baseline)")
    print(f"swarm --help:   {top * 1e3:7.1f} ms ({top / base:.1f}x the baseline)")
    print(f"{'command':>10}  {'--help ms':>9}  {'x base':>6}  heavy imports")
    for name in COMMANDS:
        t = wall([*swarm, name, "--help"])
        heavy = ", ".join(heavy_imports(name)) or "-"
        print(f"{name:>10}  {t * 1e3:9.1f}  {t / base:6.1f}  {heavy}")


if __name__ == "__main__":
    main()
