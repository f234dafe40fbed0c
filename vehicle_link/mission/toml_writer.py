"""TOML text of scenario-shaped data: the one writer of scenario files and of the defaults
shown in the scenario reference.

Scenario TOML holds tables, arrays, booleans, integers, floats and strings; numpy scalars
and arrays count as the Python values they hold. Anything else (None, an object) is a
TypeError naming its dotted key, as the loader names keys (`vehicles[2].position`).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np
import tomli_w

#: The line breaks and indents tomli_w puts in an array, taken out so that each array is on
#: one line as in the built-in files. No other line of the text ends in "[" or ",": strings
#: are written with their line breaks escaped.
_ARRAY_BREAKS = ((re.compile(r",\n\s*\]"), "]"), (re.compile(r",\n\s*"), ", "),
                 (re.compile(r"\[\n\s*"), "["))  # fmt: skip


def plain(value: object, key: str = "") -> Any:
    """`value` as the Python values TOML writes: numpy scalars and arrays as Python ones,
    tuples as lists, tables and arrays walked; TypeError for anything TOML cannot hold."""
    if isinstance(value, np.ndarray | np.generic):
        value = value.tolist()
    if isinstance(value, Mapping):
        return {k: plain(v, f"{key}.{k}" if key else str(k)) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, bool | int | float | str):
        return value
    raise TypeError(f"{key or 'value'}: no TOML form for {value!r}")


def toml_text(data: Mapping[str, object]) -> str:
    """The TOML document of a scenario-shaped table (keys, tables, arrays of tables)."""
    text = tomli_w.dumps(plain(data))
    for pattern, joint in _ARRAY_BREAKS:
        text = pattern.sub(joint, text)
    return text


def toml_value(value: object) -> str:
    """The TOML text of one value that is not a table, on one line: `20.0`, `"hold"`,
    `[0.0, 1.0]`."""
    text = toml_text({"v": value})
    if not text.startswith("v = "):
        raise TypeError(f"no one-line TOML form for {value!r}")
    return text.removeprefix("v = ").removesuffix("\n")
