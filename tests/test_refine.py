"""Refinement steps on hand-made graphs (seed 000 Figs. 1-3) and property tests."""

from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nerve_cad.constants import PROTRUDING_KEEP_CUBES
from nerve_cad.evaluation.metrics import chamfer_mean
from nerve_cad.graph.pwl import trace_paths
from nerve_cad.graph.refine import (
    RefineOptions,
    isolated_pairs,
    merge_multipaths,
    reconnect,
    reconnect_corners,
    refine,
    remove_protruding,
    remove_short_paths,
)
from nerve_cad.values.grid import PWLGraph, cube_size

R = 64
L = cube_size(R)
#: refine without the B-rep constraint
KEEP = RefineOptions(keep_protruding=True)


class _Builder:
    """Collects polylines into one graph; returns vertex indices of each piece."""

    def __init__(self):
        self.pts: list[np.ndarray] = []
        self.edges: list[tuple[int, int]] = []

    def vertex(self, p) -> int:
        self.pts.append(np.asarray(p, float))
        return len(self.pts) - 1

    def polyline(self, pts, *, start: int | None = None, end: int | None = None) -> list[int]:
        idx = [start] if start is not None else []
        idx += [self.vertex(p) for p in pts]
        if end is not None:
            idx.append(end)
        self.edges += list(zip(idx[:-1], idx[1:], strict=True))
        return idx

    def graph(self) -> PWLGraph:
        return PWLGraph(np.array(self.pts), np.array(self.edges, dtype=np.int64).reshape(-1, 2))


def _line(a, b, n):
    return np.linspace(np.asarray(a, float), np.asarray(b, float), n)


def _n_components_edges(g):
    return len(trace_paths(g))


def test_broken_curve_reconnects():
    b = _Builder()
    left = b.polyline(_line([0, 0, 0], [10 * L, 0, 0], 11))
    right = b.polyline(_line([12.5 * L, 0, 0], [25 * L, 0, 0], 11))
    g = reconnect(b.graph(), resolution=R)
    assert (left[-1], right[0]) in set(map(tuple, g.edges.tolist()))
    paths = trace_paths(g)
    assert len(paths) == 1 and len(paths[0].vertices) == 22
    # refine keeps the isolated open curve whole
    out = refine(b.graph(), resolution=R)
    assert len(out.vertices) == 22 and (out.degrees() == 1).sum() == 2


def test_broken_curve_beyond_distance_stays_broken():
    b = _Builder()
    b.polyline(_line([0, 0, 0], [10 * L, 0, 0], 11))
    b.polyline(_line([14.5 * L, 0, 0], [25 * L, 0, 0], 11))
    g = reconnect(b.graph(), resolution=R)
    assert len(g.edges) == len(b.graph().edges)


def test_inconsistent_tangents_do_not_reconnect():
    # two parallel pieces ending side by side, both pointing +x: t1.t2 + t2.t3 = 0
    b = _Builder()
    b.polyline(_line([0, 0, 0], [10 * L, 0, 0], 11))
    b.polyline(_line([0, 2 * L, 0], [10 * L, 2 * L, 0], 11))
    g = reconnect(b.graph(), resolution=R)
    assert len(g.edges) == 20
    # a right-angle turn across the gap scores just under sqrt 2 (1.406)
    b = _Builder()
    b.polyline(_line([-10 * L, 0, 0], [0, 0, 0], 11))
    b.polyline(_line([L, 0.8 * L, 0], [L, 10.8 * L, 0], 11))
    g = reconnect(b.graph(), resolution=R)
    assert len(g.edges) == 20


def test_reconnect_each_vertex_once_nearest_first():
    # one end with two candidate partners: the nearer wins, the other stays open
    b = _Builder()
    a = b.polyline(_line([-10 * L, 0, 0], [0, 0, 0], 11))
    near = b.polyline(_line([1.5 * L, 0, 0], [12 * L, 0, 0], 11))
    far = b.polyline(_line([3 * L, 0.2 * L, 0], [13 * L, 0.2 * L, 0], 11))
    g = reconnect(b.graph(), resolution=R)
    new = set(map(tuple, g.edges.tolist())) - set(map(tuple, b.graph().edges.tolist()))
    assert (a[-1], near[0]) in new
    assert all(far[0] not in e for e in new)


def test_reconnect_distance_is_the_papers_frame_distance_at_every_resolution():
    # delta_r defaults to 0.125 frame units (the paper's 4 l at r = 64): a gap of 0.1 is
    # closed at r = 32 and 64 alike, one of 0.15 at neither; 4 cubes at r = 32 closes both
    for gap, joined in ((0.1, True), (0.15, False)):
        b = _Builder()
        a = b.polyline(_line([-0.5, 0, 0], [0, 0, 0], 11))
        c = b.polyline(_line([gap, 0, 0], [gap + 0.5, 0, 0], 11))
        g = b.graph()
        link = {a[-1], c[0]}
        for r in (32, 64):
            edges = reconnect(g, resolution=r).edges.tolist()
            assert any(set(e) == link for e in edges) is joined, (gap, r)
        four = reconnect(g, resolution=32, distance_cubes=4.0).edges.tolist()
        assert any(set(e) == link for e in four)


def test_broken_corner_rejoined_by_corner_reconnection():
    # an L whose corner cube is missing: the paper's test cannot join it, the rays meet
    b = _Builder()
    h = b.polyline(_line([-10 * L, 0, 0], [-L, 0, 0], 10))
    v = b.polyline(_line([0, L, 0], [0, 10 * L, 0], 10))
    g = b.graph()
    assert len(reconnect(g, resolution=R).edges) == len(g.edges)
    out = reconnect_corners(g, resolution=R)
    assert (h[-1], v[0]) in _edge_set(out)
    assert len(refine(g, resolution=R).vertices) == 20
    no_corners = RefineOptions(corners=False)
    assert len(refine(g, resolution=R, options=no_corners).vertices) == 20  # isolated: kept


def test_broken_box_corner_and_t_rejoined():
    # three edges of a box corner, corner cube missing; and a T whose foot is broken
    b = _Builder()
    x = b.polyline(_line([L, 0, 0], [12 * L, 0, 0], 12))
    y = b.polyline(_line([0, L, 0], [0, 12 * L, 0], 12))
    z = b.polyline(_line([0, 0, L], [0, 0, 12 * L], 12))
    g = reconnect_corners(b.graph(), resolution=R)
    deg = g.degrees()
    assert deg[[x[0], y[0], z[0]]].sum() == 7  # one pair joined, the third end onto it
    b = _Builder()
    bar = b.polyline(_line([-10 * L, 0, 0], [10 * L, 0, 0], 21))
    foot = b.polyline(_line([0, 2 * L, 0], [0, 12 * L, 0], 11))
    g = reconnect_corners(b.graph(), resolution=R)
    assert (bar[10], foot[0]) in _edge_set(g)


def test_corner_reconnection_leaves_parallel_and_far_ends():
    b = _Builder()
    b.polyline(_line([0, 0, 0], [10 * L, 0, 0], 11))
    b.polyline(_line([0, 2 * L, 0], [10 * L, 2 * L, 0], 11))  # side by side, same way
    b.polyline(_line([0.5, 0.5, 0], [0.5, 0.5 + 10 * L, 0], 11))  # far away
    g = b.graph()
    assert _edge_set(reconnect_corners(g, resolution=R)) == _edge_set(g)


def _square_loop(b, n=10, z=0.0):
    """A closed square loop with n vertices per side; returns its vertex indices."""
    c = [[0, 0, z], [n * L, 0, z], [n * L, n * L, z], [0, n * L, z]]
    idx = []
    for k in range(4):
        idx += [b.vertex(p) for p in _line(c[k], c[(k + 1) % 4], n + 1)[:-1]]
    b.edges += list(zip(idx, idx[1:] + idx[:1], strict=True))
    return idx


def test_short_spur_removed():
    """A spur of 3 vertices off a loop (4 with the junction) goes under the paper's N_p = 5,
    stays under the default 3; one of a single vertex goes under both."""
    b = _Builder()
    loop = _square_loop(b)
    spur = b.polyline(_line([2 * L, -L, 0], [2 * L, -3 * L, 0], 3), start=loop[2])
    g = remove_short_paths(b.graph(), min_vertices=5)
    assert g.degrees()[spur[1:]].sum() == 0
    assert g.degrees()[loop].tolist() == [2] * len(loop)
    paper = replace(KEEP, min_path_vertices=5)
    assert len(refine(b.graph(), resolution=R, options=paper).vertices) == len(loop)
    assert remove_short_paths(b.graph()).degrees()[spur[1:]].sum() > 0
    tiny = b.polyline([[7 * L, -L, 0]], start=loop[7])
    assert remove_short_paths(b.graph()).degrees()[tiny[1:]].sum() == 0


def test_isolated_short_curve_removed():
    b = _Builder()
    _square_loop(b)
    b.polyline(_line([0.5, 0.5, 0.5], [0.5 + 3 * L, 0.5, 0.5], 4))
    out = refine(b.graph(), resolution=R, options=replace(KEEP, min_path_vertices=5))
    assert len(out.vertices) == 40  # the paper's N_p = 5 removes a 4-vertex curve
    b.polyline(_line([0.2, 0.5, 0.5], [0.2 + L, 0.5, 0.5], 2))
    assert len(refine(b.graph(), resolution=R, options=KEEP).vertices) == 44  # N_p = 3


def test_isolated_pair_kept_on_exact_points_unless_near_others_or_noisy():
    """Two joined cube points on their own (a hole under a cube across) survive refinement
    on exact points; the paper removes them; near another curve or in a prediction too."""
    b = _Builder()
    _square_loop(b)
    far = b.polyline([[0.3, 0.3, 0.5], [0.3 + 0.6 * L, 0.3, 0.5]])
    near = b.polyline([[5 * L, 0.5 * L, 0], [5.6 * L, 0.5 * L, 0]])  # 0.5 l off the square
    g = b.graph()
    assert isolated_pairs(g, resolution=R, exact=True).sum() == 1
    assert isolated_pairs(g, resolution=R).sum() == 0  # not said to be exact: a prediction
    out = refine(g, resolution=R, options=KEEP, exact=True)
    assert len(out.vertices) == 42
    assert any(np.array_equal(v, g.vertices[far[0]]) for v in out.vertices)
    assert not any(np.array_equal(v, g.vertices[near[0]]) for v in out.vertices)
    no_pairs = RefineOptions(keep_protruding=True, keep_pairs=False)
    assert len(refine(g, resolution=R, options=no_pairs, exact=True).vertices) == 40
    assert len(refine(g, resolution=R, options=KEEP).vertices) == 40


def test_long_spur_removed_unless_keep_protruding():
    b = _Builder()
    loop = _square_loop(b)
    spur = b.polyline(_line([5 * L, -L, 0], [5 * L, -12 * L, 0], 12), start=loop[5])
    g = b.graph()
    assert remove_short_paths(g).edges.shape == g.edges.shape  # long: not a short path
    pruned = remove_protruding(g)
    assert pruned.degrees()[spur[1:]].sum() == 0
    # the paper's 2-core rule; refine's default keeps a branch this long (11 l >= 8 l)
    two_core = RefineOptions(protruding_keep_cubes=np.inf)
    assert len(refine(g, resolution=R, options=two_core).vertices) == len(loop)
    assert len(refine(g, resolution=R).vertices) == len(loop) + 12
    kept = refine(g, resolution=R, options=KEEP)
    assert len(kept.vertices) == len(loop) + 12
    assert (kept.degrees() == 3).sum() == 1


def test_tree_component_keeps_longest_path():
    b = _Builder()
    main = b.polyline(_line([0, 0, 0], [20 * L, 0, 0], 21))
    b.polyline(_line([10 * L, L, 0], [10 * L, 8 * L, 0], 8), start=main[10])
    g = remove_protruding(b.graph())
    deg = g.degrees()
    assert deg[main].tolist() == [1] + [2] * 19 + [1]
    assert len(g.edges) == 20


def _theta(offset, n=10):
    """Junctions A, B joined by a straight path, a bent path (offset in y) and a far loop."""
    b = _Builder()
    a = b.vertex([0, 0, 0])
    z = b.vertex([n * L, 0, 0])
    straight = b.polyline(_line([0, 0, 0], [n * L, 0, 0], n + 1)[1:-1], start=a, end=z)
    t = np.linspace(0, 1, n + 1)[1:-1]
    bent = np.stack([t * n * L, offset * np.sin(np.pi * t), 0 * t], 1)
    bent_idx = b.polyline(bent, start=a, end=z)
    up = np.concatenate(
        [
            _line([0, 0, 0], [0, -n * L, 0], n + 1)[1:],
            _line([0, -n * L, 0], [n * L, -n * L, 0], n + 1)[1:],
            _line([n * L, -n * L, 0], [n * L, 0, 0], n + 1)[1:-1],
        ]
    )
    b.polyline(up, start=a, end=z)
    return b.graph(), straight, bent_idx


def test_double_path_between_junctions_merged():
    g, straight, bent = _theta(0.8 * L)
    out = merge_multipaths(g, resolution=R)
    deg = out.degrees()
    assert deg[bent[1:-1]].sum() == 0  # the longer (bent) path goes
    assert np.all(deg[straight] == 2)  # junctions now degree 2
    assert len(trace_paths(out)) == 1 and trace_paths(out)[0].closed


def test_paths_far_apart_kept():
    g, straight, bent = _theta(6 * L)
    a = g.vertices[straight]
    bb = g.vertices[bent]
    assert chamfer_mean(a, bb).value > 2 * L
    out = merge_multipaths(g, resolution=R)
    assert out.edges.shape == g.edges.shape
    assert len(refine(g, resolution=R).edges) == len(g.edges)


def test_infinite_multipath_distance_merges_far_paths():
    g, _, bent = _theta(6 * L)
    out = merge_multipaths(g, resolution=R, distance_cubes=np.inf)
    assert out.degrees()[bent[1:-1]].sum() == 0


# ---- property tests ----------------------------------------------------------------------


def _random_graph(seed: int, n_curves: int, n_extra: int) -> PWLGraph:
    """Random walks with step ~l plus a few random short edges (a noisy prediction)."""
    rng = np.random.default_rng(seed)
    pts, edges = [], []
    for _ in range(n_curves):
        k = int(rng.integers(1, 30))
        start = rng.uniform(-0.3, 0.3, 3)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        steps = d * L + rng.normal(scale=0.4 * L, size=(k, 3))
        walk = start + np.cumsum(steps, axis=0)
        base = len(pts)
        pts += list(walk)
        edges += [(base + i, base + i + 1) for i in range(k - 1)]
    pts = np.array(pts).reshape(-1, 3)
    if len(pts) > 1 and n_extra:
        from scipy.spatial import cKDTree

        pairs = cKDTree(pts).query_pairs(2.5 * L, output_type="ndarray")
        if len(pairs):
            pick = rng.choice(len(pairs), size=min(n_extra, len(pairs)), replace=False)
            edges += [tuple(p) for p in pairs[pick]]
    return PWLGraph(pts, np.array(edges, dtype=np.int64).reshape(-1, 2))


def _edge_set(g):
    return set(map(tuple, g.edges.tolist()))


graphs = st.builds(_random_graph, st.integers(0, 2**31 - 1), st.integers(0, 8), st.integers(0, 15))


@settings(max_examples=60, deadline=None)
@given(graphs)
def test_removal_steps_properties(g):
    n1 = int((g.degrees() == 1).sum())
    for step in (remove_short_paths, remove_protruding):
        out = step(g)
        assert np.array_equal(out.vertices, g.vertices)
        assert _edge_set(out) <= _edge_set(g)
        assert int((out.degrees() == 1).sum()) <= n1
    out = merge_multipaths(g, resolution=R)
    assert _edge_set(out) <= _edge_set(g)
    assert _edge_set(merge_multipaths(out, resolution=R)) == _edge_set(out)
    pr = remove_protruding(g)
    assert _edge_set(remove_protruding(pr)) == _edge_set(pr)


@settings(max_examples=60, deadline=None)
@given(graphs, st.booleans(), st.booleans())
def test_refine_properties(g, keep, paper):
    # paper: the 2-core B-rep rule; else the default (dangling branches >= 8 l stay)
    opts = RefineOptions(keep_protruding=keep)
    if paper:
        opts = replace(opts, protruding_keep_cubes=np.inf)
    out = refine(g, resolution=R, options=opts)
    # vertices are input vertices, in input order
    if len(out.vertices):
        match = (out.vertices[:, None, :] == g.vertices[None, :, :]).all(-1)
        assert match.any(1).all()
        first = match.argmax(1)
        assert np.all(np.diff(first) > 0)
    assert np.all(out.degrees() > 0)
    if not keep:
        # B-rep constraint: degree-1 vertices only at the ends of isolated open curves
        # (paper) or of dangling branches at least PROTRUDING_KEEP_CUBES long (default)
        deg = out.degrees()
        for p in trace_paths(out):
            if not p.closed and 1 in (deg[p.vertices[0]], deg[p.vertices[-1]]):
                if paper:
                    assert deg[p.vertices[0]] == 1 and deg[p.vertices[-1]] == 1
                elif max(deg[p.vertices[0]], deg[p.vertices[-1]]) >= 3:
                    length = np.linalg.norm(np.diff(out.vertices[p.vertices], axis=0), axis=1)
                    assert length.sum() >= PROTRUDING_KEEP_CUBES * L - 1e-12
    # without reconnection refine is idempotent
    no_reconnect = replace(opts, reconnect_distance_cubes=0)
    once = refine(g, resolution=R, options=no_reconnect)
    twice = refine(once, resolution=R, options=no_reconnect)
    assert np.array_equal(once.vertices, twice.vertices)
    assert _edge_set(once) == _edge_set(twice)


def test_close_real_paths_kept_true_double_path_merged():
    """Two real curves 1.5 l apart between the same junctions (a step) stay; the paper's
    mean-Chamfer test would merge them. A path traced twice within 0.8 l still merges."""
    g, straight, bent = _theta(1.5 * L)
    assert chamfer_mean(g.vertices[straight], g.vertices[bent]).value < 2 * L
    kept = merge_multipaths(g, resolution=R)
    assert kept.edges.shape == g.edges.shape
    merged = merge_multipaths(g, resolution=R, metric="chamfer")
    assert merged.degrees()[bent[1:-1]].sum() == 0
    g2, _, bent2 = _theta(0.8 * L)
    assert merge_multipaths(g2, resolution=R).degrees()[bent2[1:-1]].sum() == 0


def test_refine_on_exact_points_merges_only_nearly_coincident_paths():
    """Exact points: two paths 0.8 l apart are two real curves (a curve is not traced twice
    on exact points); the same paths in a prediction merge (delta_p, 2 l)."""
    g, straight, bent = _theta(0.8 * L)
    out = refine(g, resolution=R, exact=True)
    assert len(out.vertices) == len(g.vertices)  # both kept
    merged = refine(g, resolution=R, options=RefineOptions(multipath_exact_cubes=np.inf),
                    exact=True)
    assert len(merged.vertices) == len(g.vertices) - len(bent) + 2
    g1, _, bent1 = _theta(0.5 * L)
    assert len(refine(g1, resolution=R, exact=True).vertices) == len(g1.vertices) - len(bent1) + 2
    assert len(refine(g, resolution=R).vertices) == len(g.vertices) - len(bent) + 2


def test_paths_within_hausdorff_but_far_on_average_kept():
    """Everywhere within delta_p (the paper's 2 l) but 1.2 l apart on average: two curves, not
    one."""
    g, straight, bent = _theta(1.9 * L)
    out = merge_multipaths(g, resolution=R, distance_cubes=2.0)
    assert np.all(out.degrees()[bent[1:-1]] == 2)
    merged = merge_multipaths(g, resolution=R, distance_cubes=2.0, mean_cubes=np.inf)
    assert merged.degrees()[bent[1:-1]].sum() == 0
    # the default delta_p (1 l): 1.9 l apart at the middle, two curves whatever the mean
    assert np.all(merge_multipaths(g, resolution=R, mean_cubes=np.inf).degrees()[bent[1:-1]]
                  == 2)


def test_protruding_keep_cubes_keeps_long_spur_only():
    b = _Builder()
    loop = _square_loop(b)
    long_spur = b.polyline(_line([5 * L, -L, 0], [5 * L, -12 * L, 0], 12), start=loop[5])
    short_spur = b.polyline(_line([-L, 5 * L, 0], [-6 * L, 5 * L, 0], 6), start=loop[35])
    g = b.graph()
    out = remove_protruding(g, resolution=R, keep_cubes=8.0)
    deg = out.degrees()
    assert deg[long_spur[0]] == 3 and deg[long_spur[-1]] == 1
    assert np.all(deg[long_spur[1:-1]] == 2)
    assert deg[short_spur[1:]].sum() == 0  # 6 l: under 8 l, removed
    assert remove_protruding(g).degrees()[long_spur[1:]].sum() == 0  # the paper: all go
    ref = refine(g, resolution=R, options=RefineOptions(protruding_keep_cubes=8.0))
    assert len(ref.vertices) == len(loop) + 12
    try:
        remove_protruding(g, keep_cubes=8.0)
    except ValueError as err:
        assert "resolution" in str(err)
    else:
        raise AssertionError("a finite keep_cubes without the resolution must raise")
