"""Fitting the live view into a terminal (pure arithmetic on cell counts): which vehicle
columns fit a width, and how the vehicles show in fewer lines than there are vehicles."""

from __future__ import annotations

from collections.abc import Sequence

#: Status events shown however short the terminal.
EVENTS_MIN = 2
#: Characters a table column takes besides its cells: a space either side and a rule.
COLUMN_EDGE = 3


def fit_columns(widths: Sequence[int], width: int, dropped_first: Sequence[int]) -> list[int]:
    """The columns (indices, in order) of a boxed table whose cells are `widths` characters
    wide that fit `width` characters, the `dropped_first` ones going first, in that order;
    the others are always kept."""
    kept = list(range(len(widths)))
    for index in dropped_first:
        if sum(widths[i] + COLUMN_EDGE for i in kept) + 1 <= width:
            break
        kept.remove(index)
    return kept


def fleet_cells(cells: Sequence[str], width: int, lines: int) -> list[str]:
    """`cells` in lines of at most `width` characters, at most `lines` of them (at least
    one), in columns of equal width; when they do not all fit, the last cell says how many
    are left out ("+5 more")."""
    cell = max(len(c) for c in cells) + 2 if cells else 1
    per_line = max(1, width // cell)
    room = per_line * max(1, lines)
    if len(cells) > room:
        cells = [*cells[: room - 1], f"+{len(cells) - room + 1} more"]
    rows = [cells[i : i + per_line] for i in range(0, len(cells), per_line)]
    return ["".join(c.ljust(cell) for c in row).rstrip() for row in rows]
