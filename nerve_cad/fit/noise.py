"""How scattered a PWL graph's points are, to scale the fit tolerances (``adapt_to_noise``).

The figure is the median distance of the degree-2 vertices to the line through their two
neighbours: about 0 for ground-truth cube points on lines, ~0.2 l for points jittered by
0.15 l.
"""

from __future__ import annotations

import numpy as np

from ..graph.pwl import adjacency
from ..values.grid import PWLGraph

__all__ = ["pwl_noise"]


def _collinear_distances(graph: PWLGraph) -> np.ndarray:
    """(K,) distance of each degree-2 vertex to the line through its two neighbours
    (computed once per graph)."""
    memo = graph._memo
    if "collinear" not in memo:
        memo["collinear"] = _collinear(graph)
        memo["collinear"].flags.writeable = False
    return memo["collinear"]


def _collinear(graph: PWLGraph) -> np.ndarray:
    adj = adjacency(graph)
    deg = np.diff(adj.indptr)
    ids = np.flatnonzero(deg == 2)
    if len(ids) == 0:
        return np.zeros(0)
    nb = adj.indices[adj.indptr[ids][:, None] + np.arange(2)[None, :]]
    v = graph.vertices
    a, b, p = v[nb[:, 0]], v[nb[:, 1]], v[ids]
    ab = b - a
    n = np.linalg.norm(ab, axis=1)
    return np.linalg.norm(np.cross(p - a, ab), axis=1) / np.where(n > 0, n, 1.0)


def pwl_noise(graph: PWLGraph) -> float:
    """The scatter of a PWL graph's points: the median, over vertices of degree 2, of the
    distance from the vertex to the line through its two neighbours (frame units; about
    0 for exact points on lines, ~0.2 l for points jittered by 0.15 l).

    Returns:
        float; 0.0 without degree-2 vertices.
    """
    d = _collinear_distances(graph)
    return float(np.median(d)) if len(d) else 0.0

