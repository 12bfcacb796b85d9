"""PWL refinement (seed 000, Sec. A.2): reconnection, extra-edge removal, multi-path merging.

The steps live in the modules ``reconnect`` (step 1), ``prune`` (step 2) and ``multipath``
(step 3) and are re-exported here. Each is its own function on a ``PWLGraph`` and keeps the
vertex array as it is (only edges change), so steps compose and results compare index by
index; ``refine`` runs them in the paper's order and finally drops the vertices left without
edges. Distances are given in cube edges ``l = 2 / r`` (``resolution`` converts them to frame
units), with the defaults from ``nerve_cad.constants``: the paper's delta_r = 4 l (Table 1);
N_p = 3 and delta_p = 1 l, where the paper has 5 and 2 l (measured on predicted grids of real
parts, docs/benchmarks.md "Refinement defaults on predicted grids").

Decisions where the paper is silent (the steps' own are in their modules):
- On exact points (``exact=True``: a ground-truth grid's cube points) ``refine``
  merges paths only within ``MULTIPATH_EXACT_DISTANCE_CUBES`` (0.6 l) Hausdorff distance:
  there a curve is not traced twice, and paths further apart are real close curves.
- ``isolated_pairs`` (beyond the paper, ``RefineOptions.keep_pairs``): two joined cube
  points on their own, more than a cube from any other, are a closed curve under about a
  cube across (a small hole) cut once by a cube face; on exact points they are set aside
  before the other steps (which would remove them or join them to a neighbour) and put
  back at the end, for ``fit_curves`` to make them a small circle.
- ``refine`` runs reconnection once, then the removal steps and multi-path merging in a
  loop until the graph stops changing, so ``refine`` without reconnection is idempotent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..constants import (
    MIN_PATH_VERTICES,
    MULTIPATH_DISTANCE_CUBES,
    MULTIPATH_EXACT_DISTANCE_CUBES,
    MULTIPATH_MEAN_CUBES,
    PROTRUDING_KEEP_CUBES,
    RECONNECT_CONSISTENCY,
    TINY_LOOP_CLEARANCE_CUBES,
)
from ..values.grid import PWLGraph, cube_size
from .multipath import merge_multipaths
from .prune import _MAX_ROUNDS, remove_protruding, remove_short_paths
from .pwl import add_edges, drop_isolated, graph_equal, remove_edges
from .reconnect import reconnect, reconnect_corners

__all__ = [
    "reconnect",
    "reconnect_corners",
    "remove_short_paths",
    "remove_protruding",
    "merge_multipaths",
    "refine",
    "RefineOptions",
    "isolated_pairs",
]


def isolated_pairs(graph: PWLGraph, *, resolution: int, exact: bool = False) -> np.ndarray:
    """Boolean (E,) mask of the edges whose both ends have degree 1 (two joined cubes on
    their own: a closed curve under about a cube across, cut once by a cube face) more than
    ``TINY_LOOP_CLEARANCE_CUBES * l`` from any other vertex; all False unless the points
    are ``exact`` (a ground-truth grid; among predicted points such a pair is noise)."""
    deg = graph.degrees()
    e = graph.edges
    mask = (deg[e[:, 0]] == 1) & (deg[e[:, 1]] == 1) if len(e) else np.zeros(0, bool)
    l = cube_size(resolution)
    if not exact:
        mask[:] = False
    if mask.any():
        from scipy.spatial import cKDTree

        tree = cKDTree(graph.vertices)
        for i in np.flatnonzero(mask):
            near = tree.query_ball_point(graph.vertices[e[i]], TINY_LOOP_CLEARANCE_CUBES * l)
            if len(set().union(*near)) > 2:
                mask[i] = False
    return mask


@dataclass(frozen=True)
class RefineOptions:
    """Options of ``refine`` (the defaults are the back end's: the paper's delta_r, N_p = 3
    and delta_p = 1 l where the paper has 5 and 2 l, and the steps beyond it); change one
    field with ``dataclasses.replace(options, field=value)``.

    Attributes:
        keep_protruding: keep long dangling branches (no B-rep constraint).
        reconnect_distance_cubes, consistency, tangent_edges: see ``reconnect``
            (``reconnect_distance_cubes=0`` turns reconnection off; None: the paper's
            4 l at r = 64 as a frame distance, ``RECONNECT_DISTANCE``).
        min_path_vertices: N_p, see ``remove_short_paths``.
        multipath_distance_cubes: delta_p, see ``merge_multipaths``.
        multipath_mean_cubes, multipath_metric: see ``merge_multipaths``
            (``multipath_metric="chamfer"``: the paper's test; another value makes
            ``refine`` raise ``merge_multipaths``' ValueError).
        protruding_keep_cubes: dangling branches at least this long survive the B-rep
            constraint (``float("inf")``: the paper's 2-core rule).
        corners: also close breaks at corners and junctions (``reconnect_corners``,
            beyond the paper) after the paper's reconnection.
        keep_pairs: set the ``isolated_pairs`` aside before the other steps and put them
            back afterwards (beyond the paper, which removes them as short paths; fitting
            makes them small circles). Only on exact points (see ``isolated_pairs``).
        multipath_exact_cubes: with ``multipath_metric="hausdorff"`` on exact points,
            delta_p is at most this: only paths within it of each other are one curve
            (beyond the paper; ``float("inf")`` keeps delta_p).
    """

    keep_protruding: bool = False
    reconnect_distance_cubes: float | None = None
    consistency: float = RECONNECT_CONSISTENCY
    tangent_edges: int = 1
    min_path_vertices: int = MIN_PATH_VERTICES
    multipath_distance_cubes: float = MULTIPATH_DISTANCE_CUBES
    multipath_mean_cubes: float = MULTIPATH_MEAN_CUBES
    multipath_metric: str = "hausdorff"
    protruding_keep_cubes: float = PROTRUDING_KEEP_CUBES
    corners: bool = True
    keep_pairs: bool = True
    multipath_exact_cubes: float = MULTIPATH_EXACT_DISTANCE_CUBES


def refine(
    graph: PWLGraph, *, resolution: int, options: RefineOptions | None = None,
    exact: bool = False,
) -> PWLGraph:
    """The paper's refinement: reconnect, remove extra edges, merge multi-paths.

    Args:
        graph: the PWL graph (frame coordinates).
        resolution: grid resolution r.
        options: the steps' thresholds and switches (``RefineOptions``); None: the
            defaults.
        exact: the graph is a ground-truth grid's (cube points exact): isolated pairs are
            kept and multi-paths merge only within ``multipath_exact_cubes``.

    Returns:
        The refined graph without isolated vertices; its vertices are a subset of the
        input's, in the input's order.

    Raises:
        ValueError: an unknown ``options.multipath_metric`` (from ``merge_multipaths``).
    """
    o = RefineOptions() if options is None else options
    multipath_distance_cubes = o.multipath_distance_cubes
    tighter = (
        o.multipath_metric == "hausdorff" and o.multipath_exact_cubes < multipath_distance_cubes
    )
    if tighter and exact:
        multipath_distance_cubes = o.multipath_exact_cubes
    pairs = np.zeros((0, 2), dtype=np.int64)
    if o.keep_pairs and exact:
        mask = isolated_pairs(graph, resolution=resolution, exact=True)
        if mask.any():
            pairs = graph.edges[mask]
            graph = remove_edges(graph, mask)
    if o.reconnect_distance_cubes is None or o.reconnect_distance_cubes > 0:
        graph = reconnect(
            graph,
            resolution=resolution,
            distance_cubes=o.reconnect_distance_cubes,
            consistency=o.consistency,
            tangent_edges=o.tangent_edges,
        )
        if o.corners:
            graph = reconnect_corners(
                graph, resolution=resolution, distance_cubes=o.reconnect_distance_cubes
            )
    for _ in range(_MAX_ROUNDS):
        before = graph
        graph = remove_short_paths(graph, min_vertices=o.min_path_vertices)
        if not o.keep_protruding:
            graph = remove_protruding(
                graph, resolution=resolution, keep_cubes=o.protruding_keep_cubes
            )
        graph = merge_multipaths(
            graph,
            resolution=resolution,
            distance_cubes=multipath_distance_cubes,
            mean_cubes=o.multipath_mean_cubes,
            metric=o.multipath_metric,
        )
        if graph_equal(before, graph):
            break
    if len(pairs):
        graph = add_edges(graph, pairs)
    return drop_isolated(graph)
