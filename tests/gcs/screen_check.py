"""Reading a drawn live view: whether each vehicle's id and status show."""

from __future__ import annotations

import re
from collections.abc import Mapping

#: A vehicle table row, with or without its outer edges: "12 │ ... │ flying".
ROW = r"^\s*[│┃]?\s*{vid}\s+[│┃].*[│┃]\s*{status}\s*[│┃]?$"
#: A cell of the summary that stands in for the table: "12 flying".
CELL = r"(^|\s){vid} {status}(\s|$)"


def shows(text: str, statuses: Mapping[int, str]) -> bool:
    """Whether every vehicle's id and status show together on a line of `text`."""
    lines = text.splitlines()
    return all(
        any(
            re.match(ROW.format(vid=vid, status=re.escape(status)), line)
            or re.search(CELL.format(vid=vid, status=re.escape(status)), line)
            for line in lines
        )
        for vid, status in statuses.items()
    )
