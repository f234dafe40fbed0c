"""Child processes for end-to-end tests: `swarm` commands (optionally inside a network
namespace) whose output lines are collected as they come, so a test can wait on a line."""

from __future__ import annotations

import asyncio
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import IO

#: Seconds a child gets to stop after Ctrl-C before it is killed.
STOP_TIMEOUT = 15.0


def swarm(*args: str) -> list[str]:
    """The argv of a `swarm` command run by this interpreter."""
    return [sys.executable, "-m", "gcs.cli", *args]


class Child:
    """A started process; reader threads collect its stdout and stderr lines."""

    def __init__(self, argv: list[str]) -> None:
        self.argv = argv
        self.popen = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._changed = threading.Condition()
        self._readers = [
            threading.Thread(target=self._read, args=(stream, lines), daemon=True)
            for stream, lines in (
                (self.popen.stdout, self.stdout),
                (self.popen.stderr, self.stderr),
            )
        ]
        for reader in self._readers:
            reader.start()

    def _read(self, stream: IO[bytes] | None, lines: list[str]) -> None:
        assert stream is not None
        for raw in stream:
            with self._changed:
                lines.append(raw.decode(errors="replace").rstrip("\n"))
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def alive(self) -> bool:
        return self.popen.poll() is None

    def wait_for(self, test: Callable[[str], bool], timeout: float, stream: str = "stdout") -> str:
        """The first line of `stream` (from the start) passing `test`; AssertionError if the
        process ends or `timeout` s pass first."""
        lines = self.stdout if stream == "stdout" else self.stderr
        deadline = time.monotonic() + timeout
        seen = 0
        with self._changed:
            while True:
                for line in lines[seen:]:
                    if test(line):
                        return line
                seen = len(lines)
                if not self.alive() and not any(r.is_alive() for r in self._readers):
                    raise AssertionError(f"process ended\n{self.tail()}")
                left = deadline - time.monotonic()
                if left <= 0 or not self._changed.wait(left):
                    raise AssertionError(f"no such line on {stream} in {timeout} s\n{self.tail()}")

    def wait_for_match(self, pattern: str, timeout: float, stream: str = "stdout") -> str:
        return self.wait_for(lambda line: re.search(pattern, line) is not None, timeout, stream)

    def tail(self, n: int = 20) -> str:
        return "\n".join([" ".join(self.argv), *self.stderr[-n:]])

    def stop(self) -> None:
        """Ctrl-C, then kill if it does not stop in STOP_TIMEOUT s; the readers drain."""
        if self.alive():
            self.popen.send_signal(signal.SIGINT)

    def reap(self) -> None:
        try:
            self.popen.wait(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(timeout=5)
        for reader in self._readers:
            reader.join(timeout=5)


class Group(list[Child]):
    """The children of one `processes` block; `start` adds one more."""

    def start(self, argv: list[str]) -> Child:
        self.append(Child(argv))
        return self[-1]


@contextmanager
def processes(*argvs: list[str]) -> Iterator[Group]:
    """Start each command; on exit interrupt them all (Ctrl-C, last first), then reap."""
    started = Group()
    try:
        for argv in argvs:
            started.start(argv)
        yield started
    finally:
        for child in reversed(started):
            child.stop()
        for child in started:
            child.reap()


async def finished(proc: asyncio.subprocess.Process, timeout: float) -> tuple[int, str, str]:
    """An asyncio child run to its end within `timeout` s (killed past it): its exit status,
    stdout and stderr."""
    try:
        async with asyncio.timeout(timeout):
            out, err = await proc.communicate()
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    assert proc.returncode is not None
    return proc.returncode, out.decode(), err.decode()
