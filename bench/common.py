"""Shared pieces of the process-level benchmarks: the machine line, per-process CPU and
memory from /proc, percentiles, child processes that are always cleaned up, and scenario
files derived from a built-in one.

The benchmarks that use it run as modules from the repository root
(`.venv/bin/python -m bench.NAME`), so that `bench` and `tests` import as packages.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench.emulator_sockets import _proc_cpu_seconds as cpu_seconds
from bench.emulator_sockets import _proc_rss_kib as rss_kib
from bench.run import machine
from vehicle_link.mission.derive import derive_scenario

__all__ = [
    "Children",
    "CpuWindow",
    "cpu_seconds",
    "machine_line",
    "percentiles",
    "rss_kib",
    "write_scenario",
]

REPO = Path(__file__).resolve().parent.parent


def machine_line() -> str:
    """The machine (CPU model, cores, OS, Python, numpy) and its load average now."""
    one, five, fifteen = os.getloadavg()
    return f"{machine()}; load average {one:.2f} {five:.2f} {fifteen:.2f} at start"


def percentiles(values: Sequence[float] | np.ndarray, qs: Sequence[float] = (50, 95, 99)) -> str:
    """'p50 p95 p99' of values in ms (values in s), or dashes when there are none."""
    if len(values) == 0:
        return " ".join(f"{'-':>7}" for _ in qs)
    return " ".join(f"{v * 1e3:7.2f}" for v in np.percentile(values, qs))


@dataclass
class Child:
    name: str
    proc: subprocess.Popen[bytes]
    log: Path

    def tail(self, lines: int = 5) -> str:
        text = self.log.read_text(errors="replace").strip().splitlines()
        return "\n".join(text[-lines:])

    def wait_log(self, text: str, timeout: float, times: int = 1) -> bool:
        """Wait until `text` has appeared `times` times in the log; False on timeout or if
        the child exits first."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.proc.poll() is None:
            if self.log.read_text(errors="replace").count(text) >= times:
                return True
            time.sleep(0.2)  # polling a log file, not synchronising
        return False

    def interrupt(self, timeout: float) -> None:
        """SIGINT, then SIGKILL if still running after timeout s."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)


@dataclass
class Children:
    """Python child processes (`python -m MODULE ARGS` from the repository root), each
    logging to its own file. `with Children() as kids:`; on exit (also on error or Ctrl-C)
    every child gets SIGINT, and SIGKILL after `grace` s."""

    grace: float = 15.0
    started: list[Child] = field(default_factory=list)
    _logs: tempfile.TemporaryDirectory[str] | None = None

    def __enter__(self) -> Children:
        self._logs = tempfile.TemporaryDirectory(prefix="bench-")
        return self

    def start(self, name: str, module: str, *args: str, cores: set[int] | None = None) -> Child:
        """`python -m module args`, its output in a log; pinned to `cores` when given."""
        assert self._logs is not None, "use `with Children() as kids`"
        log = Path(self._logs.name) / f"{name}.log"
        pin = None if cores is None else (lambda: os.sched_setaffinity(0, cores))
        with log.open("wb") as out:
            proc = subprocess.Popen(
                [sys.executable, "-m", module, *args],
                cwd=REPO, stdout=out, stderr=subprocess.STDOUT,
                preexec_fn=pin,  # noqa: PLW1509 (it only calls sched_setaffinity)
            )  # fmt: skip
        child = Child(name, proc, log)
        self.started.append(child)
        return child

    def check(self) -> None:
        """Raise, naming the child and its last log lines, if one has exited."""
        for child in self.started:
            if child.proc.poll() is not None:
                raise RuntimeError(
                    f"{child.name} exited with {child.proc.returncode}:\n{child.tail()}"
                )

    def stop(self) -> None:
        """SIGINT every running child (last started first), wait, kill stragglers."""
        for child in reversed(self.started):
            if child.proc.poll() is None:
                child.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + self.grace
        for child in self.started:
            child.interrupt(max(deadline - time.monotonic(), 0.1))

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop()
        finally:
            if self._logs is not None:
                self._logs.cleanup()


class CpuWindow:
    """CPU use of processes over a window: `start()`, later `percent()` (% of one core each,
    by pid; a process that has exited reads as NaN)."""

    def __init__(self, pids: Sequence[int]) -> None:
        self.pids = list(pids)
        self._t0 = 0.0
        self._cpu0: dict[int, float] = {}

    def start(self) -> None:
        self._t0 = time.monotonic()
        self._cpu0 = {pid: cpu_seconds(pid) for pid in self.pids}

    def percent(self) -> dict[int, float]:
        wall = time.monotonic() - self._t0
        out = {}
        for pid in self.pids:
            try:
                out[pid] = 100.0 * (cpu_seconds(pid) - self._cpu0[pid]) / wall
            except OSError:
                out[pid] = float("nan")
        return out


def write_scenario(
    folder: Path,
    name: str,
    positions: Sequence[Sequence[float]],
    base: str = "paper-1",
    **tables: dict[str, object],
) -> Path:
    """`folder/name.toml`: scenario `base` renamed, with one vehicle per start position
    (x, y, z, m, mission frame) and the given keys of its tables replaced (e.g.
    laws={"r_a": 3.0}); checked by the loader, as the commands will read it."""

    def edit(data: dict[str, Any]) -> None:
        data["vehicles"] = [{"position": list(p)} for p in positions]
        for table, values in tables.items():
            data[table] = {**data[table], **values}

    return derive_scenario(folder, name, edit, base)[0]
