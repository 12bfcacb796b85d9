"""PWL refinement (seed 000, Sec. A.2): reconnection, extra-edge removal, multi-path merging.

Each step is its own function on a ``PWLGraph`` and keeps the vertex array as it is (only
edges change), so steps compose and results compare index by index; ``refine`` runs them
in the paper's order and finally drops the vertices left without edges. Distances are
given in cube edges ``l = 2 / r`` (``resolution`` converts them to frame units), with the
defaults from ``nerve_cad.constants``: the paper's delta_r = 4 l (Table 1); N_p = 3 and
delta_p = 1 l, where the paper has 5 and 2 l (measured on predicted grids of real parts,
docs/benchmarks.md "Refinement defaults on predicted grids").

Decisions where the paper is silent:
- Tangents at a degree-1 vertex are taken from the PWL itself (Fig. 1): ``t1`` at ``p1``
  points *out of* p1's curve (from the vertex ``tangent_edges`` edges back to p1), ``t3`` at
  ``p2`` points *into* p2's curve (from p2 to the vertex ``tangent_edges`` edges along it),
  ``t2 = (p2 - p1) / |p2 - p1|``; two collinear halves of a broken curve score 2.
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
- ``merge_multipaths`` compares paths between the same two vertices of degree > 2. The
  paper's test (``metric="chamfer"``) is the symmetric Chamfer distance of their vertices
  (mean of the two one-sided mean nearest-neighbour distances) under delta_p. The default
  (``metric="hausdorff"``, beyond the paper) asks for one curve traced twice: the
  polylines (sampled every l / 4) within delta_p of each other everywhere (Hausdorff)
  *and* their mean distance under ``MULTIPATH_MEAN_CUBES`` (0.75 l), so two real curves
  1-3 l apart between the same junctions (steps, counterbores) both stay. Either way the
  shortest (by length) of a close group is kept and the others' edges deleted; repeated
  until nothing changes.
- On exact points (``exact=True``: a ground-truth grid's cube points) ``refine``
  merges paths only within ``MULTIPATH_EXACT_DISTANCE_CUBES`` (0.6 l) Hausdorff distance:
  there a curve is not traced twice, and paths further apart are real close curves.
- ``reconnect_corners`` (beyond the paper, on by default in ``refine``) joins ends whose
  tangent rays meet, the breaks at corners and junctions the paper's test cannot close.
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
    CORNER_RECONNECT_MISS_CUBES,
    MIN_PATH_VERTICES,
    MULTIPATH_DISTANCE_CUBES,
    MULTIPATH_EXACT_DISTANCE_CUBES,
    MULTIPATH_MEAN_CUBES,
    PROTRUDING_KEEP_CUBES,
    RECONNECT_CONSISTENCY,
    RECONNECT_DISTANCE_CUBES,
    TINY_LOOP_CLEARANCE_CUBES,
)
from ..evaluation.metrics import chamfer_mean, nearest_both
from ..values.grid import PWLGraph, cube_size
from .pwl import (
    add_edges,
    adjacency,
    connected_components,
    drop_isolated,
    graph_equal,
    remove_edges,
    trace_paths,
)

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

#: Safety bound on the fix-point loops (each round removes something or stops).
_MAX_ROUNDS = 100


def _drop_paths(graph: PWLGraph, edge_lists) -> PWLGraph:
    """The graph without the edges listed in ``edge_lists`` (a list of edge-index arrays)."""
    mask = np.zeros(len(graph.edges), dtype=bool)
    mask[np.concatenate(edge_lists)] = True
    return remove_edges(graph, mask)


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
    distance_cubes: float = RECONNECT_DISTANCE_CUBES,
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
        distance_cubes: delta_r in cube edges.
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
    delta = float(distance_cubes) * cube_size(resolution)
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
    distance_cubes: float = RECONNECT_DISTANCE_CUBES,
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
    delta, miss = float(distance_cubes) * l, float(miss_cubes) * l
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


def remove_short_paths(graph: PWLGraph, *, min_vertices: int = MIN_PATH_VERTICES) -> PWLGraph:
    """Step 2a: remove paths that start at a degree-1 vertex and have < ``min_vertices``.

    A path's vertices are counted with both ends. Repeats until no such path is left.
    Vertices are kept (those left isolated have degree 0).
    """
    for _ in range(_MAX_ROUNDS):
        deg = graph.degrees()
        drop = []
        for p in trace_paths(graph):
            if p.closed:
                continue
            s, e = p.vertices[0], p.vertices[-1]
            if (deg[s] == 1 or deg[e] == 1) and len(p.vertices) < min_vertices:
                drop.append(p.edges)
        if not drop:
            return graph
        graph = _drop_paths(graph, drop)
    return graph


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
    for _ in range(_MAX_ROUNDS):
        deg = graph.degrees()
        drop = []
        for p in trace_paths(graph):
            if p.closed:
                continue
            ds, de = deg[p.vertices[0]], deg[p.vertices[-1]]
            if min(ds, de) != 1 or max(ds, de) < 3:
                continue
            if _path_length(graph.vertices, p.vertices) < max_length:
                drop.append(p.edges)
        if not drop:
            return graph
        graph = _drop_paths(graph, drop)
    return graph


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
            (``reconnect_distance_cubes=0`` turns reconnection off).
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
    reconnect_distance_cubes: float = RECONNECT_DISTANCE_CUBES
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
    if o.reconnect_distance_cubes > 0:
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
