"""Extra-edge removal (seed 000, Sec. A.2, step 2): short paths and protruding branches.

Each step keeps the vertex array as it is (only edges go; removed vertices get degree 0).
Distances are given in cube edges ``l = 2 / r``; N_p = 3 (``MIN_PATH_VERTICES``), where the
paper has 5 (measured on predicted grids of real parts, docs/benchmarks.md "Refinement
defaults on predicted grids").

Decisions where the paper is silent:
- ``remove_short_paths`` removes every path that starts at a degree-1 vertex and has fewer
  than N_p vertices, including a whole isolated short open curve (both ends degree 1), and
  repeats until no such path is left (removing two spurs at a junction can leave a new
  degree-1 vertex).
- ``remove_protruding`` (the B-rep constraint), in the paper's form
  (``keep_cubes=inf``), keeps, in each connected component that contains a cycle, its
  2-core (everything left after repeatedly deleting degree-1 vertices): every dangling
  branch goes, however long. A component without a cycle (a tree) is an isolated open
  curve; it keeps its longest leaf-to-leaf path (by length), so a plain open polyline is
  kept whole. ``refine``'s default (``PROTRUDING_KEEP_CUBES`` = 2 l, beyond the paper)
  removes only dangling branches shorter than that, repeatedly: a true curve network has
  dangling branches where a sharp edge runs into a fillet or a tangent face, and a network's
  grid has them where it found part of a curve (on the oracle round trip's GT grids the
  2-core rule deleted them; 8 l, the earlier default, trimmed half-found curves on predicted
  grids, docs/benchmarks.md).
"""

from __future__ import annotations

import numpy as np

from ..constants import MIN_PATH_VERTICES
from ..values.grid import PWLGraph, cube_size
from .pwl import adjacency, connected_components, remove_edges, trace_paths

__all__ = ["remove_short_paths", "remove_protruding"]

#: Safety bound on the fix-point loops (each round removes something or stops).
_MAX_ROUNDS = 100


def _drop_paths(graph: PWLGraph, edge_lists) -> PWLGraph:
    """The graph without the edges listed in ``edge_lists`` (a list of edge-index arrays)."""
    mask = np.zeros(len(graph.edges), dtype=bool)
    mask[np.concatenate(edge_lists)] = True
    return remove_edges(graph, mask)


def _prune_open_paths(graph: PWLGraph, doomed) -> PWLGraph:
    """Remove the edges of every open path for which ``doomed(path, degrees, vertices)``
    holds, trace the paths of what is left again, and repeat until none is doomed."""
    for _ in range(_MAX_ROUNDS):
        deg = graph.degrees()
        drop = [p.edges for p in trace_paths(graph)
                if not p.closed and doomed(p, deg, graph.vertices)]
        if not drop:
            return graph
        graph = _drop_paths(graph, drop)
    return graph


def remove_short_paths(graph: PWLGraph, *, min_vertices: int = MIN_PATH_VERTICES) -> PWLGraph:
    """Step 2a: remove paths that start at a degree-1 vertex and have < ``min_vertices``.

    A path's vertices are counted with both ends. Repeats until no such path is left.
    Vertices are kept (those left isolated have degree 0).
    """
    def short(p, deg, vertices) -> bool:
        s, e = p.vertices[0], p.vertices[-1]
        return (deg[s] == 1 or deg[e] == 1) and len(p.vertices) < min_vertices

    return _prune_open_paths(graph, short)


def _tree_longest_path(adj, verts: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Vertex indices of the longest path (by length) in the tree spanned by ``verts``."""

    def farthest(src: int):
        dist = {src: 0.0}
        pred = {src: -1}
        stack = [src]
        while stack:
            v = stack.pop()
            for u in adj.neighbours(v):
                u = int(u)
                if u not in dist:
                    dist[u] = dist[v] + float(np.linalg.norm(vertices[u] - vertices[v]))
                    pred[u] = v
                    stack.append(u)
        far = max(dist, key=dist.get)
        return far, pred

    a, _ = farthest(int(verts[0]))
    b, pred = farthest(a)
    path = [b]
    while pred[path[-1]] != -1:
        path.append(pred[path[-1]])
    return np.array(path, dtype=np.int64)


def _path_length(vertices: np.ndarray, path_vertices: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(vertices[path_vertices], axis=0), axis=1).sum())


def _remove_short_branches(graph: PWLGraph, max_length: float) -> PWLGraph:
    """Repeatedly delete dangling branches (degree-1 end to a vertex of degree >= 3)
    shorter than ``max_length``; isolated open curves and closed loops stay."""
    def short_branch(p, deg, vertices) -> bool:
        ds, de = deg[p.vertices[0]], deg[p.vertices[-1]]
        return (min(ds, de) == 1 and max(ds, de) >= 3
                and _path_length(vertices, p.vertices) < max_length)

    return _prune_open_paths(graph, short_branch)


def remove_protruding(
    graph: PWLGraph,
    *,
    resolution: int | None = None,
    keep_cubes: float = float("inf"),
) -> PWLGraph:
    """Step 2b (B-rep constraint): remove dangling branches, keep isolated open curves.

    With the default ``keep_cubes=inf`` (the paper): in a component with a cycle only its
    2-core stays; a tree component keeps its longest leaf-to-leaf path. With a finite
    ``keep_cubes`` (needs ``resolution``) only dangling branches shorter than
    ``keep_cubes * l`` are removed, repeatedly (a sharp edge that runs into a smooth
    region, e.g. a fillet, is a long dangling branch of a true curve network and stays).
    Vertices are kept (removed ones get degree 0).

    Raises:
        ValueError: a finite ``keep_cubes`` without ``resolution``.
    """
    if len(graph.edges) == 0:
        return graph
    if np.isfinite(keep_cubes):
        if resolution is None:
            raise ValueError("remove_protruding: a finite keep_cubes needs the resolution")
        return _remove_short_branches(graph, float(keep_cubes) * cube_size(resolution))
    adj = adjacency(graph)
    deg = np.diff(adj.indptr).copy()
    n_comp, labels = connected_components(graph)
    v_count = np.bincount(labels, minlength=n_comp)
    e_count = np.bincount(labels[graph.edges[:, 0]], minlength=n_comp)
    is_tree = e_count == v_count - 1
    if not np.any(deg == 1):
        return graph
    keep_v = np.ones(len(deg), dtype=bool)
    # 2-core of the components with a cycle: peel degree-1 vertices
    stack = [int(v) for v in np.flatnonzero((deg == 1) & ~is_tree[labels])]
    while stack:
        v = stack.pop()
        if not keep_v[v] or deg[v] != 1:
            continue
        keep_v[v] = False
        for u in adj.neighbours(v):
            if keep_v[u]:
                deg[u] -= 1
                deg[v] -= 1
                if deg[u] == 1:
                    stack.append(int(u))
    edge_keep = keep_v[graph.edges[:, 0]] & keep_v[graph.edges[:, 1]]
    # trees: keep the longest path
    tree_labels = np.flatnonzero(is_tree & (v_count > 1))
    branchy = [c for c in tree_labels if np.any(deg[labels == c] > 2)]
    for c in branchy:
        verts = np.flatnonzero(labels == c)
        path = _tree_longest_path(adj, verts, graph.vertices)
        on_path = np.zeros(len(deg), dtype=bool)
        on_path[path] = True
        in_c = labels[graph.edges[:, 0]] == c
        edge_keep[in_c] = on_path[graph.edges[in_c, 0]] & on_path[graph.edges[in_c, 1]]
    if edge_keep.all():
        return graph
    return PWLGraph(graph.vertices, graph.edges[edge_keep])
