"""Field checks shared by the frozen parameter dataclasses.

Messages start with the field name and a colon ("r_a: must be ..."), which the scenario
loader turns into a dotted TOML key.
"""

from __future__ import annotations

import math


def _value(obj: object, name: str) -> float:
    return float(getattr(obj, name))


def require_positive(obj: object, *names: str) -> None:
    """Each named field must be a finite number > 0."""
    for name in names:
        value = _value(obj, name)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")


def require_nonnegative(obj: object, *names: str) -> None:
    """Each named field must be a finite number >= 0."""
    for name in names:
        value = _value(obj, name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name}: must be a finite number >= 0, got {value!r}")


def require_finite(obj: object, *names: str) -> None:
    """Each named field must be a finite number."""
    for name in names:
        value = _value(obj, name)
        if not math.isfinite(value):
            raise ValueError(f"{name}: must be a finite number, got {value!r}")
