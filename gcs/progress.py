"""A progress bar on stderr for runs that last: it appears only after PROGRESS_AFTER s."""

from __future__ import annotations

import time

from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeRemainingColumn

#: Runs are shown with a progress bar once they have taken this long (s).
PROGRESS_AFTER = 1.0


class LazyProgress:
    """A progress bar that appears only for runs taking longer than PROGRESS_AFTER."""

    def __init__(self, total: float, label: str, unit: str = "s simulated") -> None:
        self._start = time.monotonic()
        self._total = total
        self._label = label
        self._unit = unit
        self._bar: Progress | None = None
        self._task = TaskID(0)

    def __call__(self, sim_time: float) -> None:
        if self._bar is None:
            if time.monotonic() - self._start < PROGRESS_AFTER:
                return
            self._bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.completed:.1f}/{task.total:.0f} " + self._unit),
                TimeRemainingColumn(),
                console=Console(stderr=True),
                transient=True,
            )
            self._bar.start()
            self._task = self._bar.add_task(self._label, total=self._total)
        self._bar.update(self._task, completed=sim_time)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
