"""The emulator's ground truth for the page, read as it is written: the truth log
(`sim_vehicle.truth_log`, JSON Lines) that the emulator streams into the flight folder the
station records (`swarm up` has it so). The bus carries no truth, on purpose: the swarm
only ever knows the estimate.

`TruthTail.latest()` reads the lines appended since the last call and keeps the newest
frame; a line that is not a truth frame (the header, an event, a cut or malformed line) is
skipped, and counted when malformed.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

#: Bytes read at most per call (a slow page never makes the station read a whole log).
READ_LIMIT = 1 << 20


@dataclass(frozen=True)
class TruthFrame:
    """The targets' true positions and velocities (mission frame ENU, m, m/s) at bus time
    utc (s)."""

    utc: float
    targets: tuple[tuple[float, float, float], ...]
    targets_v: tuple[tuple[float, float, float], ...]

    def as_json(self) -> dict[str, Any]:
        return {
            "utc": self.utc,
            "targets": [[round(c, 3) for c in p] for p in self.targets],
            "targets_v": [[round(c, 3) for c in v] for v in self.targets_v],
        }


def _vectors(value: Any) -> tuple[tuple[float, float, float], ...]:
    """[[x, y, z], ...] of finite numbers, else ValueError."""
    if not isinstance(value, list) or not value:
        raise ValueError("not a list of vectors")
    out = []
    for row in value:
        if not (isinstance(row, list) and len(row) == 3):
            raise ValueError("not a 3-vector")
        x, y, z = (float(c) for c in row)
        if not all(math.isfinite(c) for c in (x, y, z)):
            raise ValueError("not finite")
        out.append((x, y, z))
    return tuple(out)


def parse_truth_line(line: str) -> TruthFrame | None:
    """The frame on one log line; None for a line that holds none (header, event); ValueError
    for a malformed one."""
    record = json.loads(line)
    if not isinstance(record, dict) or "targets" not in record or "utc" not in record:
        return None
    utc = float(record["utc"])
    if not math.isfinite(utc):
        raise ValueError("utc: not finite")
    targets, velocities = _vectors(record["targets"]), _vectors(record["targets_v"])
    if len(targets) != len(velocities):
        raise ValueError("targets_v: not one per target")
    return TruthFrame(utc, targets, velocities)


class TruthTail:
    """The newest frame of a truth log that may not exist yet and grows as it is read."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.frame: TruthFrame | None = None
        self.malformed = 0
        self._file: IO[str] | None = None
        self._partial = ""

    def latest(self) -> TruthFrame | None:
        if self._file is None:
            try:
                self._file = self.path.open(encoding="utf-8", errors="replace")
            except OSError:
                return self.frame  # not written yet (or unreadable): no truth to show
        text = self._partial + self._file.read(READ_LIMIT)
        lines = text.split("\n")
        self._partial = lines.pop()  # a line still being written
        if len(self._partial) > READ_LIMIT:  # no line is this long: not a truth log
            self._partial = ""
            self.malformed += 1
        for line in lines:
            if not line.strip():
                continue
            try:
                parsed = parse_truth_line(line)
            except (ValueError, TypeError, KeyError):
                self.malformed += 1
                continue
            if parsed is not None:
                self.frame = parsed
        return self.frame

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
