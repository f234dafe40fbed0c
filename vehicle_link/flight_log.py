"""Flight logs on disk: JSON Lines, written a line at a time and flushed, read back tolerantly.

The one module that writes and reads the run logs (the ground station's bus log, the
emulator's ground truth). One JSON object per line, UTF-8, no NaN/inf. Every line is handed
to the operating system as soon as it is written, so a process killed at any moment leaves
a file whose complete lines all parse; a cut last line is skipped (and counted) on reading.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Self


class FlightLogError(ValueError):
    """A log that cannot be used; str() names the file (and line) and the reason."""


class JsonlWriter:
    """Append-only JSON Lines file; `write` flushes each line."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.lines = 0
        self._file = path.open("w", encoding="utf-8", buffering=1)  # line-buffered

    def write(self, record: Mapping[str, Any]) -> None:
        """Write one record (non-finite numbers are refused with ValueError)."""
        self._file.write(json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n")
        self.lines += 1

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def read_jsonl(path: Path) -> tuple[list[dict[str, Any]], int]:
    """The records of a JSON Lines file and the number of lines skipped: a cut or corrupt
    line (a killed writer) is skipped, anything but an object per line is an error."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot read: {exc.strerror or exc}") from None
    records: list[dict[str, Any]] = []
    skipped = 0
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            skipped += 1
            continue
        if not isinstance(record, dict):
            raise FlightLogError(f"{path}:{number}: expected a JSON object per line")
        records.append(record)
    return records, skipped
