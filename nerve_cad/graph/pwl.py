"""Piecewise-linear curves: a NerVE grid as a graph, and the graph traversal the back end uses.

``grid_to_graph`` turns a ``NerveGrid`` into a ``PWLGraph`` (a vertex per occupied cube at its
curve point, an edge per face flag joining two occupied cubes). The helpers here are generic:
CSR adjacency, tracing the graph into *paths* (chains of degree-2 vertices between two vertices
of degree != 2) and *loops* (closed chains of degree-2 vertices), deleting vertices and edges,
and dropping isolated vertices. ``refine`` and ``fit`` are built on them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..values.grid import NerveGrid, PWLGraph

__all__ = [
    "grid_to_graph",
    "Adjacency",
    "adjacency",
    "Path",
    "trace_paths",
    "component_roots",
    "connected_components",
    "merge_close_ends",
    "remove_edges",
    "add_edges",
    "drop_isolated",
    "graph_equal",
]


def grid_to_graph(grid: NerveGrid) -> PWLGraph:
    """The PWL graph of a NerVE grid.

    Vertex m is cube m's curve point in the frame (``grid.global_points()``). Cube m and its
    neighbour at ``cubes[m] - e_a`` are joined when ``faces[m, a]`` is set and that neighbour
    is occupied; flags pointing at empty cubes (or out of the grid) are ignored.

    Args:
        grid: the sparse grid (M cubes).

    Returns:
        PWLGraph with vertices (M, 3) float64 (vertex order = cube order) and edges (E, 2).
    """
    m = len(grid)
    vertices = grid.global_points()
    if m == 0:
        return PWLGraph(vertices, np.zeros((0, 2), dtype=np.int64))
    r = grid.resolution
    lin = grid.linear_index()
    order = np.argsort(lin, kind="stable")
    sorted_lin = lin[order]
    cubes = grid.cubes.astype(np.int64)
    strides = np.array([r * r, r, 1], dtype=np.int64)
    pairs = []
    for a in range(3):
        src = np.flatnonzero(grid.faces[:, a] & (cubes[:, a] > 0))
        if src.size == 0:
            continue
        target = lin[src] - strides[a]
        pos = np.searchsorted(sorted_lin, target)
        pos = np.minimum(pos, m - 1)
        hit = sorted_lin[pos] == target
        pairs.append(np.stack([src[hit], order[pos[hit]]], axis=1))
    edges = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
    return PWLGraph(vertices, edges)


class Adjacency(NamedTuple):
    """CSR adjacency of a PWLGraph.

    Attributes:
        indptr: (V + 1,) int64; vertex v's neighbours are ``indices[indptr[v]:indptr[v+1]]``.
        indices: (2E,) int64 neighbour vertex indices.
        edge_ids: (2E,) int64 index into ``graph.edges`` of each adjacency entry.
    """

    indptr: np.ndarray
    indices: np.ndarray
    edge_ids: np.ndarray

    def neighbours(self, v: int) -> np.ndarray:
        return self.indices[self.indptr[v] : self.indptr[v + 1]]


def adjacency(graph: PWLGraph) -> Adjacency:
    """CSR adjacency (both directions) of ``graph``; see ``Adjacency`` (computed once per
    graph; its arrays are read-only)."""
    memo = graph._memo
    if "adjacency" not in memo:
        memo["adjacency"] = _readonly(_adjacency(graph))
    return memo["adjacency"]


def _readonly(value):
    """``value`` (a NamedTuple of arrays) with its arrays made read-only: it is shared."""
    for a in value:
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    return value


def _adjacency(graph: PWLGraph) -> Adjacency:
    v = graph.vertices.shape[0]
    e = graph.edges
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    eid = np.concatenate([np.arange(len(e)), np.arange(len(e))])
    order = np.argsort(src, kind="stable")
    counts = np.bincount(src, minlength=v)
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return Adjacency(indptr, dst[order].astype(np.int64), eid[order].astype(np.int64))


class Path(NamedTuple):
    """A chain of graph vertices.

    Attributes:
        vertices: (K,) int64 vertex indices in order. For an open path the two ends have
            degree != 2 and all interior vertices degree 2 (the ends may be the same vertex:
            a loop hanging off a junction). For a closed loop every vertex has degree 2 and
            the first vertex is not repeated at the end.
        edges: (K - 1,) int64 edge indices for an open path, (K,) for a closed loop
            (the last one joins ``vertices[-1]`` back to ``vertices[0]``).
        closed: True for a closed loop of degree-2 vertices.
    """

    vertices: np.ndarray
    edges: np.ndarray
    closed: bool


def trace_paths(graph: PWLGraph, adj: Adjacency | None = None) -> list[Path]:
    """All paths between vertices of degree != 2, and all closed loops of degree-2 vertices.

    Every edge of the graph belongs to exactly one returned path. Paths come first, in order
    of their start vertex; a path is reported once, starting at its lower-indexed end
    (ties: the lower first edge).

    Args:
        graph: the graph.
        adj: its adjacency, when already computed.

    Returns:
        list of ``Path`` (a new list; the paths, traced once per graph, are read-only).
    """
    memo = graph._memo
    if "paths" not in memo:
        memo["paths"] = [_readonly(p) for p in _trace_paths(graph, adj)]
    return list(memo["paths"])


def _trace_paths(graph: PWLGraph, adj: Adjacency | None) -> list[Path]:
    adj = adjacency(graph) if adj is None else adj
    deg_arr = np.diff(adj.indptr)
    # the walk steps one vertex at a time: plain lists index far faster than arrays
    deg = deg_arr.tolist()
    indptr, indices, edge_ids = adj.indptr.tolist(), adj.indices.tolist(), adj.edge_ids.tolist()
    used = [False] * graph.edges.shape[0]
    out: list[Path] = []

    def walk(start: int, k: int) -> tuple[list[int], list[int]]:
        prev_e = edge_ids[k]
        verts = [start]
        eds = [prev_e]
        used[prev_e] = True
        v = indices[k]
        while deg[v] == 2 and v != start:
            verts.append(v)
            a = indptr[v]
            k2 = a if edge_ids[a] != prev_e else a + 1
            prev_e = edge_ids[k2]
            if used[prev_e]:  # closed loop back to start through degree-2 vertices
                break
            used[prev_e] = True
            eds.append(prev_e)
            v = indices[k2]
        verts.append(v)
        return verts, eds

    for s in np.flatnonzero((deg_arr != 2) & (deg_arr > 0)).tolist():
        for k in range(indptr[s], indptr[s + 1]):
            if used[edge_ids[k]]:
                continue
            verts, eds = walk(s, k)
            out.append(Path(np.array(verts, np.int64), np.array(eds, np.int64), False))
    # remaining edges are in closed loops of degree-2 vertices
    first = graph.edges[:, 0].tolist()
    for e in range(len(used)):
        if used[e]:
            continue
        s = first[e]
        k = indptr[s] if edge_ids[indptr[s]] == e else indptr[s] + 1
        verts, eds = walk(s, k)
        # walk ends when it comes back to s: drop the repeated start
        if verts[-1] == s and len(verts) > 1:
            verts = verts[:-1]
        out.append(Path(np.array(verts, np.int64), np.array(eds, np.int64), True))
    return out


def connected_components(graph: PWLGraph) -> tuple[int, np.ndarray]:
    """(number of components, (V,) int labels) of the graph; isolated vertices count."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as _cc

    v = graph.vertices.shape[0]
    e = graph.edges
    mat = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(v, v))
    n, labels = _cc(mat, directed=False)
    return int(n), labels.astype(np.int64)


def component_roots(n: int, pairs) -> np.ndarray:
    """Each of ``n`` nodes' representative under the (P, 2) index ``pairs``: the smallest
    node index of its connected component ((n,) int64; a node in no pair is its own)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as _cc

    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    mat = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = _cc(mat, directed=False)
    smallest = np.full(labels.max() + 1 if n else 0, n, dtype=np.int64)
    np.minimum.at(smallest, labels, np.arange(n, dtype=np.int64))
    return smallest[labels]


def merge_close_ends(points: np.ndarray, edges: np.ndarray, ends: np.ndarray, tol: float):
    """Merge the vertices ``ends`` (indices into ``points``) that lie within ``tol`` of each
    other (transitively) into the first of them; edges renumbered, loops of one vertex
    dropped. Returns (points, edges) with the vertices' order kept."""
    from scipy.spatial import cKDTree

    n = points.shape[0]
    ends = np.asarray(ends, dtype=np.int64)
    pairs = np.zeros((0, 2), dtype=np.int64)
    if ends.size > 1:
        close = cKDTree(points[ends]).query_pairs(tol, output_type="ndarray")
        pairs = ends[close.reshape(-1, 2)]
    root = component_roots(n, pairs)
    keep = root == np.arange(n)
    new_id = np.cumsum(keep) - 1
    e = new_id[root[np.asarray(edges, dtype=np.int64).reshape(-1, 2)]]
    return points[keep], e[e[:, 0] != e[:, 1]]


def remove_edges(graph: PWLGraph, edge_mask: np.ndarray) -> PWLGraph:
    """The graph without the edges where ``edge_mask`` (E,) bool is True (vertices kept)."""
    keep = ~np.asarray(edge_mask, dtype=bool)
    return PWLGraph(graph.vertices, graph.edges[keep])


def add_edges(graph: PWLGraph, pairs: np.ndarray) -> PWLGraph:
    """The graph with the (K, 2) vertex pairs added as edges (duplicates merged)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return PWLGraph(graph.vertices, np.concatenate([graph.edges, pairs]))


def drop_isolated(graph: PWLGraph) -> PWLGraph:
    """The graph without vertices of degree 0 (remaining vertices keep their order)."""
    deg = graph.degrees()
    keep = deg > 0
    if keep.all():
        return graph
    new_index = np.cumsum(keep) - 1
    return PWLGraph(graph.vertices[keep], new_index[graph.edges])


def graph_equal(a: PWLGraph, b: PWLGraph) -> bool:
    """True when both graphs have the same vertices (bitwise, same order) and edge set."""
    return (
        a.vertices.shape == b.vertices.shape
        and bool(np.array_equal(a.vertices, b.vertices))
        and a.edges.shape == b.edges.shape
        and bool(np.array_equal(a.edges, b.edges))
    )
