"""Reconnection (seed 000, Sec. A.2, step 1): join degree-1 vertices across gaps.

Each step keeps the vertex array as it is and only adds edges. Distances are given in cube
edges ``l = 2 / r`` (``resolution`` converts them to frame units); the default gap is the
paper's delta_r = 4 l at r = 64 as a frame distance (``RECONNECT_DISTANCE``: 4 cubes at
64^3, 2 at 32^3).

Decisions where the paper is silent:
- Tangents at a degree-1 vertex are taken from the PWL itself (Fig. 1): ``t1`` at ``p1``
  points *out of* p1's curve (from the vertex ``tangent_edges`` edges back to p1), ``t3`` at
  ``p2`` points *into* p2's curve (from p2 to the vertex ``tangent_edges`` edges along it),
  ``t2 = (p2 - p1) / |p2 - p1|``; two collinear halves of a broken curve score 2.
- ``reconnect_corners`` (beyond the paper, on by default in ``refine``) joins ends whose
  tangent rays meet, the breaks at corners and junctions the paper's test cannot close.
"""

from __future__ import annotations

import numpy as np

from ..constants import (
    CORNER_RECONNECT_MISS_CUBES,
    RECONNECT_CONSISTENCY,
    RECONNECT_DISTANCE,
)
from ..values.grid import PWLGraph, cube_size
from .pwl import add_edges, adjacency

__all__ = ["reconnect", "reconnect_corners"]


def _gap(resolution: int, distance_cubes: float | None) -> float:
    """delta_r in frame units: ``distance_cubes`` cube edges, or None: the default frame
    distance ``RECONNECT_DISTANCE`` (the paper's 4 l at r = 64)."""
    if distance_cubes is None:
        return RECONNECT_DISTANCE
    return float(distance_cubes) * cube_size(resolution)


def _unit_rows(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.where(n > 0, n, 1.0)


def _end_tangents(graph: PWLGraph, ends: np.ndarray, steps: int) -> np.ndarray:
    """(K, 3) unit vectors pointing out of the curve at degree-1 vertices ``ends``."""
    adj = adjacency(graph)
    deg = np.diff(adj.indptr)
    out = np.zeros((len(ends), 3))
    for i, p in enumerate(ends):
        prev, v = int(p), int(adj.indices[adj.indptr[p]])
        for _ in range(steps - 1):
            if deg[v] != 2:
                break
            nb = adj.neighbours(v)
            nxt = int(nb[0] if nb[0] != prev else nb[1])
            prev, v = v, nxt
        out[i] = graph.vertices[p] - graph.vertices[v]
    return _unit_rows(out)


def reconnect(
    graph: PWLGraph,
    *,
    resolution: int,
    distance_cubes: float | None = None,
    consistency: float = RECONNECT_CONSISTENCY,
    tangent_edges: int = 1,
) -> PWLGraph:
    """Step 1: join pairs of degree-1 vertices that continue each other.

    Degree-1 vertices p1, p2 closer than ``distance_cubes * l`` are joined when
    ``t1.t2 + t2.t3 > consistency`` (see the module docstring for the tangents); pairs are
    taken greedily by increasing distance and each vertex is joined at most once.

    Args:
        graph: the PWL graph.
        resolution: grid resolution r (l = 2 / r).
        distance_cubes: delta_r in cube edges (None: ``RECONNECT_DISTANCE``, frame units).
        consistency: the tangent consistency threshold (sqrt 2 in the paper).
        tangent_edges: how many edges back along the curve the end tangent is measured
            (1: the last edge, as in the paper).

    Returns:
        The graph with the new edges (same vertices).
    """
    deg = graph.degrees()
    ends = np.flatnonzero(deg == 1)
    if len(ends) < 2:
        return graph
    from scipy.spatial import cKDTree

    pts = graph.vertices[ends]
    delta = _gap(resolution, distance_cubes)
    pairs = cKDTree(pts).query_pairs(delta, output_type="ndarray")
    if len(pairs) == 0:
        return graph
    out_t = _end_tangents(graph, ends, max(int(tangent_edges), 1))
    d = pts[pairs[:, 1]] - pts[pairs[:, 0]]
    dist = np.linalg.norm(d, axis=1)
    t2 = _unit_rows(d)
    t1 = out_t[pairs[:, 0]]  # out of p1's curve, towards the gap
    t3 = -out_t[pairs[:, 1]]  # into p2's curve, away from the gap
    score = np.einsum("ij,ij->i", t1, t2) + np.einsum("ij,ij->i", t2, t3)
    ok = (score > consistency) & (dist < delta) & (dist > 0)
    pairs, dist = pairs[ok], dist[ok]
    taken = np.zeros(len(ends), dtype=bool)
    new = []
    for k in np.argsort(dist, kind="stable"):
        a, b = pairs[k]
        if taken[a] or taken[b]:
            continue
        taken[a] = taken[b] = True
        new.append((ends[a], ends[b]))
    return add_edges(graph, np.array(new, dtype=np.int64)) if new else graph


def reconnect_corners(
    graph: PWLGraph,
    *,
    resolution: int,
    distance_cubes: float | None = None,
    miss_cubes: float = CORNER_RECONNECT_MISS_CUBES,
    tangent_edges: int = 3,
) -> PWLGraph:
    """Step 1b (beyond the paper): close breaks at corners and junctions.

    The paper's test joins ends that continue each other; a curve broken right at a corner
    or a junction leaves ends that turn across the gap, and the B-rep constraint would then
    remove both branches. Here two degree-1 vertices p1, p2 (outward tangents t1, t2 over
    ``tangent_edges`` edges) are joined when their tangent rays meet: the rays' closest
    points lie at most ``distance_cubes * l`` ahead of each end and at most
    ``miss_cubes * l`` apart, and the rays are not (anti)parallel. Pairs go greedily by
    gap length, each vertex once. Then each end still of degree 1 is joined to the first
    vertex its ray runs into: within ``miss_cubes * l`` of the ray, between l/2 and
    ``distance_cubes * l`` ahead (the third branch of a broken junction, a broken corner
    whose other branch survived, a broken T).

    Returns:
        The graph with the new edges (same vertices).
    """
    deg = graph.degrees()
    ends = np.flatnonzero(deg == 1)
    if len(ends) < 2:
        return graph
    from scipy.spatial import cKDTree

    l = cube_size(resolution)
    delta, miss = _gap(resolution, distance_cubes), float(miss_cubes) * l
    pts = graph.vertices[ends]
    t = _end_tangents(graph, ends, max(int(tangent_edges), 1))
    pairs = cKDTree(pts).query_pairs(2.0 * delta, output_type="ndarray")
    new: list[tuple[int, int]] = []
    joined = np.zeros(len(ends), dtype=bool)
    if len(pairs):
        a, b = pairs[:, 0], pairs[:, 1]
        d1, d2 = t[a], t[b]
        w0 = pts[a] - pts[b]
        bb = np.einsum("ij,ij->i", d1, d2)
        dd = np.einsum("ij,ij->i", d1, w0)
        ee = np.einsum("ij,ij->i", d2, w0)
        den = 1.0 - bb**2
        ok = den > 1.0 - 0.95**2  # not (anti)parallel
        den = np.where(ok, den, 1.0)
        s1 = (bb * ee - dd) / den  # along ray 1
        s2 = (ee - bb * dd) / den  # along ray 2
        gap = np.linalg.norm((pts[a] + s1[:, None] * d1) - (pts[b] + s2[:, None] * d2), axis=1)
        ok &= (s1 > -0.5 * l) & (s1 <= delta) & (s2 > -0.5 * l) & (s2 <= delta) & (gap <= miss)
        dist = np.linalg.norm(w0, axis=1)
        for k in np.flatnonzero(ok)[np.argsort(dist[ok], kind="stable")]:
            if joined[a[k]] or joined[b[k]]:
                continue
            joined[a[k]] = joined[b[k]] = True
            new.append((int(ends[a[k]]), int(ends[b[k]])))
    # ends still open: join to the vertex their ray runs into (a broken corner or junction
    # whose other branches survived, or a broken T)
    left = np.flatnonzero(~joined)
    if len(left):
        tree = cKDTree(graph.vertices)
        for i in left:
            cand = np.array(tree.query_ball_point(pts[i], delta), dtype=np.int64)
            cand = cand[cand != ends[i]]
            if len(cand) == 0:
                continue
            rel = graph.vertices[cand] - pts[i]
            along = rel @ t[i]
            off = np.linalg.norm(rel - along[:, None] * t[i], axis=1)
            good = (along > 0.5 * l) & (off <= miss)
            if good.any():
                j = cand[good][np.argmin(along[good] + 2.0 * off[good])]  # nearest the ray
                new.append((int(ends[i]), int(j)))
    return add_edges(graph, np.array(new, dtype=np.int64)) if new else graph
