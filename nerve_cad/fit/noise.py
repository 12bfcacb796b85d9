"""How scattered a PWL graph's points are: exact (ground-truth) cube points or noisy ones.

Both figures come from the distance of each degree-2 vertex to the line through its two
neighbours. ``pwl_noise`` scales the fit tolerances (``adapt_to_noise``); ``exact_points``
gates the steps meant for exact points only (tiny circles, unsplit conic paths, and in
``refine`` isolated pairs and the tighter multi-path distance).
"""

from __future__ import annotations

import numpy as np

from ..constants import EXACT_COLLINEAR_CUBES, EXACT_COLLINEAR_SHARE, EXACT_MAX_NOISE_CUBES
from ..grid import PWLGraph, cube_size
from ..pwl import adjacency

__all__ = ["exact_points", "pwl_noise"]


def _collinear_distances(graph: PWLGraph) -> np.ndarray:
    """(K,) distance of each degree-2 vertex to the line through its two neighbours
    (computed once per graph: ``exact_points`` and ``pwl_noise`` both ask)."""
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


def exact_points(graph: PWLGraph, *, resolution: int) -> bool:
    """True for exact (ground-truth) cube points: at least ``EXACT_COLLINEAR_SHARE`` of the
    degree-2 vertices within ``EXACT_COLLINEAR_CUBES * l`` of the line through their
    neighbours (straight sharp edges), or ``pwl_noise`` under ``EXACT_MAX_NOISE_CUBES * l``
    (GT grids without lines). Predicted and jittered points are neither."""
    l = cube_size(resolution)
    d = _collinear_distances(graph)
    if len(d) == 0:
        return False
    if float(np.mean(d <= EXACT_COLLINEAR_CUBES * l)) >= EXACT_COLLINEAR_SHARE:
        return True
    return float(np.median(d)) <= EXACT_MAX_NOISE_CUBES * l


def pwl_noise(graph: PWLGraph) -> float:
    """The scatter of a PWL graph's points: the median, over vertices of degree 2, of the
    distance from the vertex to the line through its two neighbours (frame units; about
    0 for exact points on lines, ~0.2 l for points jittered by 0.15 l).

    Returns:
        float; 0.0 without degree-2 vertices.
    """
    d = _collinear_distances(graph)
    return float(np.median(d)) if len(d) else 0.0

