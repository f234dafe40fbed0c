"""Neighbour search shared by the repulsion cut-off and the envelope's separation stage."""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Up to this many drones a dense distance matrix is cheaper than building a k-d tree.
DENSE_LIMIT = 64

IndexPairs = tuple[NDArray[np.intp], NDArray[np.intp]]


@lru_cache(maxsize=DENSE_LIMIT)
def upper_pairs(n: int) -> IndexPairs:
    """Every index pair (i, j), i < j, of n points, sorted by i then j (read-only arrays)."""
    i, j = np.triu_indices(n, k=1)
    return _frozen(i), _frozen(j)


@lru_cache(maxsize=DENSE_LIMIT)
def ordered_pairs(n: int) -> IndexPairs:
    """Every ordered index pair (i, j), i != j, of n points, sorted by i then j (read-only)."""
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    return _frozen(i), _frozen(j)


def _frozen(a: NDArray[np.intp]) -> NDArray[np.intp]:
    a = a.astype(np.intp)
    a.flags.writeable = False
    return a


class NeighbourSearch:
    """Pairs of the points p (N, 3), m, within radii, for the laws of one step to share:
    a dense distance matrix up to DENSE_LIMIT points, beyond a k-d tree (O(N log N)) built
    at the first query. A query within the widest radius searched so far filters its pairs
    by distance instead of searching again."""

    def __init__(self, p: NDArray[np.float64]) -> None:
        self._p = p
        self._tree: Any = None
        self._widest: tuple[float, NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]
        self._widest = (-math.inf, *_no_pairs())

    def pairs(self, radius: float) -> NDArray[np.intp]:
        """Index pairs (i, j), i < j, closer than or at `radius` (m), (M, 2): sorted by i
        then j up to DENSE_LIMIT points, in no particular order beyond."""
        return self.near(radius)[0]

    def near(
        self, radius: float
    ) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
        """The `pairs` within radius (m), with their offsets p_i - p_j (M, 3) and squared
        distances (M,) (read-only arrays)."""
        widest, pairs, offsets, gaps = self._widest
        if radius <= widest:
            if radius == widest:
                return pairs, offsets, gaps
            near = gaps <= radius * radius
            return pairs[near], offsets[near], gaps[near]
        n = self._p.shape[0]
        if n < 2:
            return _no_pairs()
        if n <= DENSE_LIMIT:
            pairs = np.column_stack(upper_pairs(n))
        else:
            if self._tree is None:
                from scipy.spatial import cKDTree  # past DENSE_LIMIT: scipy costs a start 0.5 s

                self._tree = cKDTree(self._p, balanced_tree=False, compact_nodes=False)
            pairs = np.asarray(self._tree.query_pairs(radius, output_type="ndarray"), dtype=np.intp)
        offsets = np.take(self._p, pairs[:, 0], axis=0) - np.take(self._p, pairs[:, 1], axis=0)
        gaps = np.einsum("ij,ij->i", offsets, offsets)
        near = gaps <= radius * radius
        if not near.all():
            pairs, offsets, gaps = pairs[near], offsets[near], gaps[near]
        for a in (pairs, offsets, gaps):
            a.flags.writeable = False
        self._widest = radius, pairs, offsets, gaps
        return pairs, offsets, gaps


def _no_pairs() -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """An empty answer of `NeighbourSearch.near`."""
    return np.zeros((0, 2), dtype=np.intp), np.zeros((0, 3)), np.zeros(0)
