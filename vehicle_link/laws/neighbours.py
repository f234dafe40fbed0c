"""Neighbour search shared by the repulsion cut-off and the envelope's separation stage."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: Up to this many drones a dense distance matrix is cheaper than building a k-d tree.
DENSE_LIMIT = 64


def close_pairs(p: NDArray[np.float64], radius: float) -> NDArray[np.intp]:
    """Index pairs (i, j), i < j, of the points p (N, 3) closer than or at `radius` (m).

    Returns an (M, 2) array. Dense O(N^2) for small N, a k-d tree (O(N log N)) beyond."""
    n = p.shape[0]
    if n < 2:
        return np.zeros((0, 2), dtype=np.intp)
    if n <= DENSE_LIMIT:
        d = p[:, None, :] - p[None, :, :]
        i, j = np.nonzero(np.triu((d * d).sum(axis=-1) <= radius * radius, k=1))
        return np.column_stack([i, j]).astype(np.intp)
    from scipy.spatial import cKDTree  # only past DENSE_LIMIT: scipy costs a start 0.5 s

    return np.asarray(cKDTree(p).query_pairs(radius, output_type="ndarray"), dtype=np.intp)
