"""What the STEP writer needs of a CurveSet besides OpenCascade: the edge plan.

:func:`plan_edges` does the writer's numpy work on the curve values: the model's scale, the
distinct vertex points (junctions first, then every curve end, merged within a tolerance),
each curve's two vertices (checked against whether it is closed), and each curve sampled at
``CHECK_SAMPLES`` parameters, against which the OCC curve made from it is checked.
:func:`converters.step.write.curveset_to_edges` then only builds and checks OCC objects.

Kept apart so that the work can run in another process than the OCC build:
``extract``'s STEP writer (``background``) loads OpenCascade alone, and evaluating a B-spline
(scipy.interpolate, half a second to import) or merging the vertices (scipy.spatial) stays
with the caller, which has both loaded already.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from nerve_cad.constants import STEP_VERTEX_MERGE_REL

__all__ = ["CHECK_SAMPLES", "EdgePlan", "check_parameters", "plan_edges"]

#: Parameters per curve at which an OCC B-spline is compared with its value.
CHECK_SAMPLES = 33
#: Every SCALE_STRIDE-th sample measures the model's extent (9 per curve).
_SCALE_STRIDE = 4


class EdgePlan(NamedTuple):
    """The kernel-free layout of a CurveSet's edges.

    Attributes:
        scale: the diagonal of the curves' samples' bounding box (at least 1e-9).
        vertices: (V, 3) distinct vertex points.
        ends: (C, 2) int64, each curve's start and end vertex (rows of ``vertices``; the
            same row for a closed curve).
        samples: (C, CHECK_SAMPLES, 3) each curve at :func:`check_parameters`.
    """

    scale: float
    vertices: np.ndarray
    ends: np.ndarray
    samples: np.ndarray


def check_parameters(curve) -> np.ndarray:
    """The CHECK_SAMPLES parameters of ``curve`` at which its samples are taken."""
    return np.linspace(curve.t0, curve.t1, CHECK_SAMPLES)


def _merged_vertices(junctions: np.ndarray, ends: np.ndarray, tolerance: float):
    """Greedy clustering in input order (junctions first, so they are the representatives):
    the distinct points and, per curve, the index of its start and end vertex."""
    from scipy.spatial import cKDTree

    cand = np.concatenate([junctions.reshape(-1, 3), ends.reshape(-1, 3)])
    tree = cKDTree(cand)
    rep = -np.ones(len(cand), dtype=np.int64)
    points = []
    for i in range(len(cand)):
        if rep[i] >= 0:
            continue
        rep[i] = len(points)
        for j in tree.query_ball_point(cand[i], tolerance):
            if rep[j] < 0:
                rep[j] = len(points)
        points.append(cand[i])
    ids = rep[len(junctions.reshape(-1, 3)):].reshape(-1, 2)
    return np.asarray(points).reshape(-1, 3), ids


def plan_edges(curveset, *, merge_tolerance: float | None = None) -> EdgePlan:
    """The edge plan of a non-empty CurveSet (see the module docstring).

    Args:
        curveset: a :class:`nerve_cad.values.grid.CurveSet` with at least one curve.
        merge_tolerance: end points (and junctions) closer than this become one vertex;
            default ``STEP_VERTEX_MERGE_REL`` times the curves' bounding-box diagonal.

    Raises:
        ValueError: no curves; a closed curve whose ends got different vertices, or an
            open one whose ends got the same vertex (the message names the curve).
    """
    from nerve_cad.values.curves import curve_type_name

    curves = curveset.curves
    if not curves:
        raise ValueError("the CurveSet has no curves; nothing to plan")
    samples = np.stack([c.evaluate(check_parameters(c)) for c in curves])
    extent = samples[:, ::_SCALE_STRIDE].reshape(-1, 3)
    scale = float(max(np.linalg.norm(extent.max(axis=0) - extent.min(axis=0)), 1e-9))
    tol = float(STEP_VERTEX_MERGE_REL * scale if merge_tolerance is None else merge_tolerance)
    ends = np.stack([np.stack((c.start, c.end)) for c in curves])
    vertices, ids = _merged_vertices(np.asarray(curveset.junctions, np.float64), ends, tol)
    for i, c in enumerate(curves):
        what = f"curve {i} ({curve_type_name(c)})"
        closed = c.is_closed
        if closed and ids[i, 0] != ids[i, 1]:
            raise ValueError(f"{what}: closed curve whose ends got different vertices")
        if not closed and ids[i, 0] == ids[i, 1]:
            raise ValueError(
                f"{what}: open curve whose ends are within the vertex merge tolerance "
                f"{tol:.3g}; pass a smaller merge_tolerance"
            )
    return EdgePlan(scale, vertices, ids, samples)
