"""NerVE ground truth: GT PWL curves from curve values, and the GT grids.

Seed 000, Sec. B: each GT parametric curve is sampled uniformly by arc length (the GT PWL
curves, ``gt_polyline``), then voxelised (``nerve_cad.labels.voxelize``: every cube a segment passes
through is occupied, every face it crosses is flagged, the cube's point is the midpoint of the
curve inside it). ``build_labels`` does both for a model's curves in its frame.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..constants import GT_SAMPLING_STEP_CUBES, RESOLUTIONS
from ..graph.pwl import merge_close_ends
from ..values.grid import cube_size
from .voxelize import voxelize, voxelize_arrays

__all__ = [
    "PolylineSet",
    "gt_polyline",
    "voxelize",
    "voxelize_arrays",
    "Labels",
    "build_labels",
    "default_step",
]

#: Curve end points closer than this (frame units) are merged into one polyline vertex.
_ENDPOINT_MERGE = 1e-6


class PolylineSet(NamedTuple):
    """GT PWL curves as a graph.

    Attributes:
        points: (K, 3) float64 vertices.
        edges: (E, 2) int64 vertex index pairs; each curve's edges are consecutive and in
            curve order.
    """

    points: np.ndarray
    edges: np.ndarray


def default_step(resolutions=RESOLUTIONS) -> float:
    """GT sampling step: ``GT_SAMPLING_STEP_CUBES`` cube edges of the finest resolution."""
    return GT_SAMPLING_STEP_CUBES * cube_size(max(int(r) for r in resolutions))


def gt_polyline(
    curves, *, step: float | None = None, merge_tolerance: float = _ENDPOINT_MERGE
) -> PolylineSet:
    """GT PWL curves: each curve sampled uniformly by arc length, samples joined in order.

    Closed curves close up (last sample joined to the first, no duplicate point); curves of
    zero length are left out. End
    points of open curves that coincide within ``merge_tolerance`` become one vertex, so
    curves meeting at a junction share it.

    Args:
        curves: iterable of curve values (``nerve_cad.values.curves``).
        step: the largest arc length between samples; default ``default_step()``.
        merge_tolerance: distance under which curve end points are merged.

    Returns:
        PolylineSet.

    Raises:
        ValueError: step <= 0.
    """
    step = default_step() if step is None else float(step)
    if not step > 0:
        raise ValueError(f"step must be > 0, got {step}")
    pts_list: list[np.ndarray] = []
    edge_list: list[np.ndarray] = []
    ends: list[int] = []  # vertex ids of open-curve end points
    base = 0
    for c in curves:
        if not c.length() > 0:  # a degenerate curve is a point, not a curve: left out
            continue
        p = np.asarray(c.sample(step), dtype=np.float64)
        closed = bool(c.is_closed) and p.shape[0] >= 3
        if closed:
            p = p[:-1]
        k = p.shape[0]
        idx = np.arange(base, base + k, dtype=np.int64)
        e = np.stack([idx[:-1], idx[1:]], axis=1)
        if closed:
            e = np.vstack([e, [[idx[-1], idx[0]]]])
        else:
            ends.extend([base, base + k - 1])
        pts_list.append(p)
        edge_list.append(e)
        base += k
    if not pts_list:
        return PolylineSet(np.zeros((0, 3)), np.zeros((0, 2), dtype=np.int64))
    points = np.vstack(pts_list)
    edges = np.vstack(edge_list)
    if len(ends) > 1 and merge_tolerance > 0:
        points, edges = merge_close_ends(points, edges, np.asarray(ends), merge_tolerance)
    return PolylineSet(points, edges)


class Labels(NamedTuple):
    """The GT labels of a model: its GT polyline, its grids, and the item arrays.

    Attributes:
        polyline: PolylineSet in the frame.
        grids: {r: NerveGrid}.
        arrays: ``gt_points`` (K,3) float32, ``gt_edges`` (E,2) int64, and the
            ``r{r}_cubes``/``r{r}_faces``/``r{r}_points`` of every grid.
    """

    polyline: PolylineSet
    grids: dict
    arrays: dict


def build_labels(curves, frame, resolutions=RESOLUTIONS, *, step: float | None = None) -> Labels:
    """GT labels of curves given in the model's own coordinates.

    Args:
        curves: curve values in model coordinates.
        frame: ``Frame`` mapping the model into the normalised frame.
        resolutions: grid resolutions (each >= 8).
        step: GT sampling step in frame units; default ``default_step(resolutions)``.

    Returns:
        Labels.
    """
    from ..values.curves import transform_curve

    resolutions = tuple(int(r) for r in resolutions)
    step = default_step(resolutions) if step is None else float(step)
    s = 1.0 / frame.scale
    fc = [transform_curve(c, s, -frame.center * s) for c in curves]
    poly = gt_polyline(fc, step=step)
    grids = {r: voxelize(poly.points, poly.edges, r) for r in resolutions}
    arrays = {"gt_points": poly.points.astype(np.float32), "gt_edges": poly.edges}
    for grid in grids.values():
        arrays.update(grid.to_arrays())
    return Labels(poly, grids, arrays)
