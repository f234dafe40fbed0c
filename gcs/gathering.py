"""Gathering observations into one ground-station step: a camera round of N vehicles (their
reports come within a few ms of each other) makes one estimate and one command, not N.

A batch opens with the first observation after a step. It is complete once every observer
expected in it has reported, or `window` s after it opened, whichever comes first (with
nobody expected, as in the first rounds, the whole window: who else reports is unknown). An
observer is expected when its next report is due within `window` s of the batch's opening:
its latest arrival plus the interval between its last two arrivals (so vehicles whose
cameras run at other rates, or that stopped seeing the target, are not waited for). Times
are monotonic seconds of the process's clock.
"""

from __future__ import annotations

import math

#: s, the default gather window: 0, off (one step per observation, at once). Measured end to
#: end (`python -m bench.latency`, report -> setpoint, both ways in one session): with 5 ms,
#: N = 5 p50 11.3 -> 8.4 ms but p99 24.1 -> 28.2 ms; N = 50 p50 137 -> 262 ms, p99 415 ->
#: 1040 ms (the round's reports come spread over tens of ms from a busy agents' process, and
#: the cap holds each step back). A swarm whose reports arrive together can turn it on.
GATHER = 0.0


def check_window(gather: float, rate: float) -> None:
    """ValueError unless 0 <= gather (s) < 1/rate, the command period (rate: Hz)."""
    if not (math.isfinite(gather) and 0.0 <= gather < 1.0 / rate):
        raise ValueError(
            f"gather: must be a number of seconds >= 0 and shorter than the command period "
            f"1/rate = {1.0 / rate:g} s, got {gather!r}"
        )


def expected_observers(
    last: dict[int, float], interval: dict[int, float], opened: float, window: float
) -> set[int]:
    """Observers whose next report, last[i] + interval[i] (s), falls within `window` s of
    `opened` (s), either side; observers with one arrival so far have no interval and are
    not expected."""
    return {i for i, gap in interval.items() if abs(last[i] + gap - opened) <= window}


class Gathering:
    """The observers of the open batch and when it is due. `arrived` at each observation,
    `due` for when to step, `close` at the step."""

    def __init__(self, window: float) -> None:
        self.window = window
        self.opened: float | None = None  # first arrival of the open batch; None: none open
        self._waiting: set[int] = set()  # expected observers not heard from in the batch
        self._known = False  # the open batch expected someone
        self._last: dict[int, float] = {}  # observer -> its latest arrival
        self._interval: dict[int, float] = {}  # observer -> between its last two arrivals

    def arrived(self, observer: int, now: float) -> None:
        """An observation of `observer` arrived at `now` (s)."""
        if self.opened is None:
            self.opened = now
            self._waiting = expected_observers(self._last, self._interval, now, self.window)
            self._known = bool(self._waiting)
        self._waiting.discard(observer)
        previous = self._last.get(observer)
        if previous is not None:
            self._interval[observer] = now - previous
        self._last[observer] = now

    def due(self) -> float:
        """When the open batch is complete (s): its opening once every expected observer has
        reported, else (or with nobody expected) `window` s after it; +inf with no batch
        open."""
        if self.opened is None:
            return math.inf
        return self.opened if self._known and not self._waiting else self.opened + self.window

    def close(self) -> None:
        """End the open batch: its observations are stepped."""
        self.opened, self._waiting, self._known = None, set(), False
