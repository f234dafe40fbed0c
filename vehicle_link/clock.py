"""The process's one clock: bus time (UTC s, every `t` on the bus), monotonic time, and
sleeps and timeouts in that time.

A run may be sped up (`swarm up --speedup K`): each of its processes is given the same K and
the same epoch (a wall UTC instant), and its clock then reads epoch + K·(wall - epoch), so
the processes agree on the time without exchanging it; every rate, period and timeout of the
agents, the MAVLink links and the ground station is in that time, and the emulator steps
its vehicles K times faster too. K = 1 (the default) is the wall clock itself.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import time
from collections.abc import Awaitable
from dataclasses import dataclass
from typing import TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class Clock:
    """speedup: K, the clock's seconds per wall second; epoch: the wall UTC time (s) at which
    the clock reads the wall time."""

    speedup: float = 1.0
    epoch: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speedup) and self.speedup > 0):
            raise ValueError(f"speedup: must be a finite number > 0, got {self.speedup}")
        if not (math.isfinite(self.epoch) and self.epoch >= 0):
            raise ValueError(f"clock-epoch: must be a UTC time >= 0 s, got {self.epoch}")

    def now(self) -> float:
        """Bus time, UTC s."""
        return self.epoch + self.speedup * (time.time() - self.epoch)

    def monotonic(self) -> float:
        """Monotonic time (s, arbitrary origin) at the clock's rate."""
        return self.speedup * time.monotonic()

    def wall(self, seconds: float) -> float:
        """Wall seconds that `seconds` of this clock last."""
        return seconds / self.speedup

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(seconds, 0.0) / self.speedup)

    async def wait_for(self, awaitable: Awaitable[T], seconds: float | None) -> T:
        """asyncio.wait_for with the timeout in this clock's seconds."""
        wall = None if seconds is None else seconds / self.speedup
        return await asyncio.wait_for(awaitable, wall)

    def timeout(self, seconds: float | None) -> asyncio.Timeout:
        """asyncio.timeout with the delay in this clock's seconds."""
        return asyncio.timeout(None if seconds is None else max(seconds, 0.0) / self.speedup)


_PROCESS = [Clock()]  # the one clock of this process


def clock() -> Clock:
    """The process's clock (`use_clock` sets it once, at start-up)."""
    return _PROCESS[0]


def use_clock(new: Clock) -> None:
    """Make `new` the process's clock: call before anything reads the time."""
    _PROCESS[0] = new


def add_clock_arguments(p: argparse.ArgumentParser, speedup: bool = True) -> None:
    """--speedup (unless the command has its own) and --clock-epoch: a sped-up run's clock."""
    if speedup:
        p.add_argument(
            "--speedup", type=float, default=1.0,
            help="clock seconds per wall second (default 1): the run's processes all take "
            "the same --speedup and --clock-epoch",
        )  # fmt: skip
    p.add_argument(
        "--clock-epoch", type=float, metavar="UTC_S",
        help="wall UTC time (s) at which a sped-up clock reads the wall time (default: when "
        "this process starts)",
    )  # fmt: skip


def clock_of(args: argparse.Namespace) -> Clock:
    """The clock the options ask for (ValueError on a bad one)."""
    epoch = args.clock_epoch if args.clock_epoch is not None else time.time()
    return Clock(args.speedup, epoch) if args.speedup != 1.0 else Clock(1.0, 0.0)
