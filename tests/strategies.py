"""Hypothesis strategies and settings shared by the property tests."""

from __future__ import annotations

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

#: Enough examples to find edge cases, no per-example deadline (CI machines are noisy).
SETTINGS = settings(max_examples=200, deadline=None)


def coord(bound: float = 1e3) -> st.SearchStrategy[float]:
    """Finite values in ±bound (m, or m/s); magnitudes below 1e-9 are flushed to 0."""
    return st.floats(-bound, bound, allow_nan=False, allow_infinity=False).map(
        lambda x: 0.0 if abs(x) < 1e-9 else x
    )


def vec(shape: int | tuple[int, ...], bound: float = 1e3) -> st.SearchStrategy[np.ndarray]:
    """Arrays of the given shape with `coord(bound)` elements."""
    return hnp.arrays(np.float64, shape, elements=coord(bound))
