"""Multi-path merging (seed 000, Sec. A.2, step 3): one curve traced twice becomes one path.

The vertex array is kept as it is (only edges go). Distances are given in cube edges
``l = 2 / r``; delta_p = 1 l (``MULTIPATH_DISTANCE_CUBES``), where the paper has 2 l
(measured on predicted grids of real parts, docs/benchmarks.md "Refinement defaults on
predicted grids").

Decisions where the paper is silent:
- ``merge_multipaths`` compares paths between the same two vertices of degree > 2. The
  paper's test (``metric="chamfer"``) is the symmetric Chamfer distance of their vertices
  (mean of the two one-sided mean nearest-neighbour distances) under delta_p. The default
  (``metric="hausdorff"``, beyond the paper) asks for one curve traced twice: the
  polylines (sampled every l / 4) within delta_p of each other everywhere (Hausdorff)
  *and* their mean distance under ``MULTIPATH_MEAN_CUBES`` (0.75 l), so two real curves
  1-3 l apart between the same junctions (steps, counterbores) both stay. Either way the
  shortest (by length) of a close group is kept and the others' edges deleted; repeated
  until nothing changes.
"""

from __future__ import annotations

import numpy as np

from ..constants import MULTIPATH_DISTANCE_CUBES, MULTIPATH_MEAN_CUBES
from ..evaluation.metrics import chamfer_mean, nearest_both
from ..values.grid import PWLGraph, cube_size
from .prune import _MAX_ROUNDS, _drop_paths
from .pwl import trace_paths

__all__ = ["merge_multipaths"]


def _densify(pts: np.ndarray, step: float) -> np.ndarray:
    """Samples (K, 3) along a polyline (M, 3), at most ``step`` apart, vertices included."""
    if len(pts) < 2:
        return pts
    seg = np.diff(pts, axis=0)
    n = np.maximum(np.ceil(np.linalg.norm(seg, axis=1) / step).astype(int), 1)
    seg_of = np.repeat(np.arange(len(n)), n)
    within = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    t = np.concatenate([within / n[seg_of], np.ones(1)])
    idx = np.concatenate([seg_of, [len(n) - 1]])
    return pts[idx] + t[:, None] * seg[idx]


def _same_curve(a: np.ndarray, b: np.ndarray, delta: float, mean_delta: float, step: float) -> bool:
    """True when polylines a, b are one curve twice: every point of each within ``delta``
    of the other (Hausdorff) and their mean distance under ``mean_delta``."""
    # a cheap bound first: the Hausdorff distance is at least the largest gap between
    # the two bounding boxes' sides (the point of one farthest out along an axis)
    if float(np.abs(np.concatenate([a.min(0) - b.min(0), a.max(0) - b.max(0)])).max()) >= delta:
        return False
    d_ab, d_ba = nearest_both(_densify(a, step), _densify(b, step))
    return max(d_ab.max(), d_ba.max()) < delta and (d_ab.mean() + d_ba.mean()) / 2.0 < mean_delta


def merge_multipaths(
    graph: PWLGraph,
    *,
    resolution: int,
    distance_cubes: float = MULTIPATH_DISTANCE_CUBES,
    mean_cubes: float = MULTIPATH_MEAN_CUBES,
    metric: str = "hausdorff",
) -> PWLGraph:
    """Step 3: of close paths between the same two vertices of degree > 2, keep one.

    Paths are grouped by their (unordered) end pair; within a group, taken by increasing
    length, a path close to an already kept path (``metric``: Hausdorff under
    ``distance_cubes * l`` and mean distance under ``mean_cubes * l``, or the paper's
    Chamfer distance under ``distance_cubes * l``) has its edges deleted. Repeats until
    nothing changes (deleting paths lowers degrees and can merge paths into new groups).

    Args:
        graph: the PWL graph.
        resolution: grid resolution r (l = 2 / r).
        distance_cubes: delta_p in cube edges (``np.inf``: merge every multi-path).
        mean_cubes: with ``metric="hausdorff"``, the mean distance must also be under
            this (cube edges).
        metric: ``"hausdorff"`` (default, see the module docstring) or ``"chamfer"``
            (the paper's test).

    Raises:
        ValueError: an unknown ``metric``.
    """
    if metric not in ("hausdorff", "chamfer"):
        raise ValueError(
            f"merge_multipaths: metric must be 'hausdorff' or 'chamfer', not {metric!r}"
        )
    l = cube_size(resolution)
    delta = float(distance_cubes) * l
    mean_delta = float(mean_cubes) * l if np.isfinite(delta) else np.inf
    step = 0.25 * l
    v = graph.vertices
    for _ in range(_MAX_ROUNDS):
        deg = graph.degrees()
        groups: dict[tuple[int, int], list] = {}
        for p in trace_paths(graph):
            if p.closed:
                continue
            s, e = int(p.vertices[0]), int(p.vertices[-1])
            if s == e or deg[s] <= 2 or deg[e] <= 2:
                continue
            groups.setdefault((min(s, e), max(s, e)), []).append(p)
        drop = []
        for paths in groups.values():
            if len(paths) < 2:
                continue
            lengths = [np.linalg.norm(np.diff(v[p.vertices], axis=0), axis=1).sum() for p in paths]
            kept: list[np.ndarray] = []
            for i in np.argsort(lengths, kind="stable"):
                pts = v[paths[i].vertices]
                if metric == "chamfer":
                    close = any(chamfer_mean(pts, k).value < delta for k in kept)
                else:
                    close = any(_same_curve(pts, k, delta, mean_delta, step) for k in kept)
                if close:
                    drop.append(paths[i].edges)
                else:
                    kept.append(pts)
        if not drop:
            return graph
        graph = _drop_paths(graph, drop)
    return graph
