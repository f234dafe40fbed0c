"""Start-up of the command line: wall time of `swarm --help`, of each subcommand's `--help`
(its module imported, nothing run) and what each imports of the heavy libraries; and how
soon a (re)started ground station listens on its bus endpoint (what its agents wait for).

Run with `.venv/bin/python -m bench.startup` (part of `make bench`). The baseline is a bare
`python -c pass` measured in the same run; each time is the median of REPEATS runs.
"""

from __future__ import annotations

import socket
import statistics
import subprocess
import sys
import time

from bench.common import machine_line
from gcs.cli import COMMANDS
from vehicle_link.loopback import free_port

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


def listening(argv: list[str], port: int) -> float:
    """Median time (s) from starting argv to its first accepted TCP connection on port."""
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            while child.poll() is None and time.perf_counter() - start < 30:
                try:
                    socket.create_connection(("127.0.0.1", port), timeout=0.05).close()
                    break
                except OSError:
                    time.sleep(0.01)
            times.append(time.perf_counter() - start)
        finally:
            child.terminate()
            child.wait(timeout=30)
    return statistics.median(times)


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
    port = free_port()
    gcs = [*swarm, "gcs", "--mission", "paper-1", "--headless"]
    listen = listening([*gcs, "--zenoh-listen", f"tcp/127.0.0.1:{port}"], port)
    print(f"swarm gcs listening after {listen * 1e3:.0f} ms ({listen / base:.1f}x the baseline)")


if __name__ == "__main__":
    main()
