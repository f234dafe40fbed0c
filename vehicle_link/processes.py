"""Child processes a supervisor starts and watches (`swarm up`'s children, `swarm sitl`'s
autopilots): each one's output in a log file, asked by the kernel to stop when the
supervisor dies, and reported with its last log lines when it exits on its own."""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import signal
from collections import deque
from dataclasses import dataclass
from pathlib import Path

#: Lines of a crashed child's log shown in the error.
TAIL_LINES = 15
_PR_SET_PDEATHSIG = 1


class ChildFailedError(RuntimeError):
    """A child process that exited on its own; str() names it and shows its last lines."""


def die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the supervisor dies (Linux; elsewhere
    nothing)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class Child:
    """A started child: its name, process and log file."""

    name: str
    proc: asyncio.subprocess.Process
    log: Path

    def tail(self) -> str:
        """The last TAIL_LINES lines of its log, indented."""
        with contextlib.suppress(OSError):
            lines = deque(self.log.read_text(errors="replace").splitlines(), TAIL_LINES)
            return "\n".join(f"  {line}" for line in lines)
        return "  (no output)"

    def failed(self, code: int) -> ChildFailedError:
        """The error for this child having exited with status `code` on its own."""
        return ChildFailedError(
            f"{self.name} exited with status {code}; last lines of {self.log}:\n{self.tail()}"
        )
