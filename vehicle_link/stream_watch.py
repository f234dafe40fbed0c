"""The rate of a stream an agent needs, measured window by window. Another ground station
on the same vehicle (MAVProxy, QGroundControl) asks the autopilot for rates of its own with
REQUEST_DATA_STREAM or SET_MESSAGE_INTERVAL; on ArduPilot these replace the agent's rates on
the link they share (one rate per message per link), e.g. GLOBAL_POSITION_INT at 4 Hz
instead of the control rate."""

from __future__ import annotations

from enum import StrEnum

#: Seconds of one measuring window.
WINDOW = 2.0
#: Fractions of the wanted rate: a window under STARVED of it starves the stream, until a
#: window over RECOVERED of it (the hysteresis between them: one report per fall).
STARVED, RECOVERED = 0.5, 0.8
#: Seconds a window may end late; one later than that (the agent did not run meanwhile, its
#: link's count lags) only begins the next window.
LATE = 0.5


class Verdict(StrEnum):
    """What a window's rate calls for."""

    FELL = "fell"  # under STARVED of the wanted rate, first window so: ask again, say so
    LOW = "low"  # still under it: ask again
    BACK = "back"  # starved before, now over RECOVERED of it


class RateWatch:
    """One stream's rate (Hz) from a running count of its arrivals, over the windows between
    calls to `measure`; `starved` from a window under STARVED of `wanted` Hz until one over
    RECOVERED of it."""

    def __init__(self, wanted: float, window: float = WINDOW) -> None:
        self.wanted, self.window = wanted, window
        self.starved = False
        self.rate: float | None = None  # Hz, the last window's
        self._since: tuple[float, int] | None = None  # (s, count) where the window began

    def restart(self, now: float | None = None, count: int = 0) -> None:
        """Begin a window at now (monotonic s) with `count` arrivals so far (the stream was
        just asked for); with now None, at the next `measure`."""
        self._since = None if now is None else (now, count)

    def measure(self, now: float, count: int) -> Verdict | None:
        """The verdict on the window from the last call to now (monotonic s), given the
        arrivals so far; None when nothing is called for. The first call after `restart`
        and a call more than LATE s after the window's end only begin a window."""
        since, self._since = self._since, (now, count)
        if since is None or not 0.0 < now - since[0] <= self.window + LATE:
            return None
        self.rate = (count - since[1]) / (now - since[0])
        if self.rate < STARVED * self.wanted:
            verdict = Verdict.LOW if self.starved else Verdict.FELL
            self.starved = True
            return verdict
        if self.starved and self.rate >= RECOVERED * self.wanted:
            self.starved = False
            return Verdict.BACK
        return None
