"""GT PWL curves and their voxelisation, against a slow dense-sampling reference."""

import time
import zlib
from collections import defaultdict, deque

import numpy as np
import pytest

from nerve_cad.labels.build import build_labels, gt_polyline
from nerve_cad.labels.voxelize import voxelize
from nerve_cad.values.curves import BSpline, Circle, Line
from nerve_cad.values.frame import Frame

R8 = 8


def g2f(g, r=R8):
    """Grid coordinates -> frame coordinates."""
    return np.asarray(g, dtype=float) * (2.0 / r) - 1.0


def as_dict(grid):
    return {tuple(int(v) for v in c): (f, p) for c, f, p in zip(grid.cubes, grid.faces,
                                                                  grid.points, strict=True)}


def flag_set(grid):
    return {(tuple(int(v) for v in c), a) for c, f in zip(grid.cubes, grid.faces, strict=True)
            for a in range(3) if f[a]}


# ---------------------------------------------------------------- reference


def reference(points, edges, r, *, frac=0.01):
    """Dense sampling at l * frac along every segment, in polyline (edge) order.

    Returns (cubes set, flags set, ambiguous pairs, dense samples, point per cube or None
    where the cube holds more than one run of sub-segments).
    """
    l = 2.0 / r
    h = l * frac
    sub_cube, sub_len, sub_a, sub_b, sub_edge = [], [], [], [], []
    for ei, (i, j) in enumerate(edges):
        a, b = points[i], points[j]
        n = max(int(np.ceil(np.linalg.norm(b - a) / h)), 1)
        s = np.linspace(0, 1, n + 1)
        pa = a + s[:-1, None] * (b - a)
        pb = a + s[1:, None] * (b - a)
        mid = 0.5 * (pa + pb)
        c = np.clip(np.floor((mid + 1) / l), 0, r - 1).astype(int)
        sub_cube.append(c)
        sub_len.append(np.linalg.norm(pb - pa, axis=1))
        sub_a.append(pa)
        sub_b.append(pb)
        sub_edge.append(np.full(n, ei))
    C = np.vstack(sub_cube)
    Ls = np.concatenate(sub_len)
    PA, PB = np.vstack(sub_a), np.vstack(sub_b)
    EI = np.concatenate(sub_edge)
    cubes = {tuple(c) for c in C}
    flags, ambiguous = set(), []
    # consecutive sub-segments that touch (share an end point): polyline joints included
    touching = [(k, k + 1) for k in range(len(C) - 1) if np.allclose(PB[k], PA[k + 1])]
    starts = defaultdict(list)
    for k in range(len(C)):
        starts[tuple(np.round(PA[k], 12))].append(k)
    for k in range(len(C)):
        for k2 in starts.get(tuple(np.round(PB[k], 12)), []):
            if k2 != k + 1:
                touching.append((k, k2))
    for k, k2 in touching:
        d = C[k2] - C[k]
        nz = np.nonzero(d)[0]
        if len(nz) == 1:
            a = nz[0]
            hi = C[k2] if d[a] > 0 else C[k]
            flags.add((tuple(hi), int(a)))
        elif len(nz) > 1:
            ambiguous.append((tuple(C[k]), tuple(C[k2])))
    # runs and midpoints
    pts = {}
    runs = defaultdict(list)  # cube -> list of runs, each a list of sub indices
    for k in range(len(C)):
        key = tuple(C[k])
        if runs[key] and runs[key][-1][-1] == k - 1 and np.allclose(PB[k - 1], PA[k]):
            runs[key][-1].append(k)
        else:
            runs[key].append([k])
    for key, rs in runs.items():
        if len(rs) != 1:
            pts[key] = None
            continue
        idx = rs[0]
        cum = np.cumsum(Ls[idx])
        half = cum[-1] / 2
        j = int(np.searchsorted(cum, half))
        before = cum[j] - Ls[idx[j]]
        f = (half - before) / Ls[idx[j]] if Ls[idx[j]] > 0 else 0.5
        pts[key] = PA[idx[j]] + f * (PB[idx[j]] - PA[idx[j]])
    dense = np.vstack([PA, PB[-1:]])
    return cubes, flags, ambiguous, dense, pts, EI


def box_distance(cube, samples, l):
    lo = -1 + np.asarray(cube) * l
    hi = lo + l
    d = np.maximum(np.maximum(lo - samples, samples - hi), 0)
    return float(np.min(np.linalg.norm(d, axis=1)))


def random_curves(rng, kind):
    if kind == "line":
        return [Line(rng.uniform(-0.9, 0.9, 3), rng.uniform(-0.9, 0.9, 3))]
    if kind == "circle":
        n = rng.normal(size=3)
        x = rng.normal(size=3)
        return [Circle(rng.uniform(-0.3, 0.3, 3), n, x, rng.uniform(0.1, 0.55))]
    if kind == "arc":
        n = rng.normal(size=3)
        x = rng.normal(size=3)
        t0 = rng.uniform(0, 3)
        return [Circle(rng.uniform(-0.3, 0.3, 3), n, x, rng.uniform(0.1, 0.55), t0,
                       t0 + rng.uniform(0.5, 3))]
    ctrl = rng.uniform(-0.8, 0.8, (6, 3))
    knots = np.concatenate([[0] * 4, [0.33, 0.66], [1] * 4])
    return [BSpline(knots, ctrl, 3)]


@pytest.mark.parametrize("kind", ["line", "circle", "arc", "spline"])
@pytest.mark.parametrize("r", [8, 16])
def test_matches_dense_reference(kind, r):
    rng = np.random.default_rng(zlib.crc32(f"{kind}{r}".encode()))
    l = 2.0 / r
    for _ in range(4):
        curves = random_curves(rng, kind)
        poly = gt_polyline(curves, step=0.37 * l)
        grid = voxelize(poly.points, poly.edges, r)
        ours = as_dict(grid)
        ref_cubes, ref_flags, ambiguous, dense, ref_pts, _ = reference(poly.points, poly.edges, r)
        h = 0.01 * l
        assert ref_cubes <= set(ours), "a cube the dense reference sees is missing"
        extra = set(ours) - ref_cubes
        for c in extra:  # only cubes the reference could miss: clipped within one step
            assert box_distance(c, dense, l) <= 1.01 * h, c
        # every ambiguous reference pair is joined through an occupied intermediate
        for a, b in ambiguous:
            assert a in ours and b in ours
        excused = set(extra)
        for a, b in ambiguous:
            excused |= {a, b}
        ours_flags = flag_set(grid)
        assert ref_flags <= ours_flags
        for c, a in ours_flags - ref_flags:
            nb = list(c)
            nb[a] -= 1
            assert c in excused or tuple(nb) in excused, (c, a)
        gp = {tuple(int(v) for v in c): p for c, p in zip(grid.cubes, grid.global_points(),
                                                          strict=True)}
        checked = 0
        for c, p in ref_pts.items():
            if p is None or c in excused:
                continue
            assert np.linalg.norm(gp[c] - p) <= 3 * h + 1e-6, (c, gp[c], p)
            checked += 1
        assert checked >= len(ref_pts) - len(excused) - sum(p is None for p in ref_pts.values())


def face_graph_components(grid):
    idx = {tuple(int(v) for v in c): m for m, c in enumerate(grid.cubes)}
    adj = defaultdict(set)
    for m, (c, f) in enumerate(zip(grid.cubes, grid.faces, strict=True)):
        for a in range(3):
            if f[a]:
                nb = list(int(v) for v in c)
                nb[a] -= 1
                assert tuple(nb) in idx, "face flag points to an unoccupied cube"
                adj[m].add(idx[tuple(nb)])
                adj[idx[tuple(nb)]].add(m)
    seen, comps = set(), 0
    for m in range(len(grid)):
        if m in seen:
            continue
        comps += 1
        q = deque([m])
        seen.add(m)
        while q:
            u = q.popleft()
            for v in adj[u]:
                if v not in seen:
                    seen.add(v)
                    q.append(v)
    return comps


@pytest.mark.parametrize("kind", ["line", "circle", "spline"])
def test_flags_point_to_occupied_and_connected(kind):
    rng = np.random.default_rng(5)
    for r in (8, 32, 64):
        curves = random_curves(rng, kind)
        poly = gt_polyline(curves, step=0.5 * 2 / r)
        grid = voxelize(poly.points, poly.edges, r)
        assert face_graph_components(grid) == 1
        assert np.all(np.abs(grid.points) <= 1.0)


def test_connected_through_exact_corners_and_planes():
    # a polyline made of exact grid-corner and in-plane steps
    g = np.array([[0.5, 0.5, 0.5], [2, 2, 2], [3, 2, 2], [3, 3, 2], [5, 5, 5], [5, 2, 5],
                  [1, 2, 7.5]])
    pts = g2f(g)
    edges = np.stack([np.arange(len(g) - 1), np.arange(1, len(g))], axis=1)
    grid = voxelize(pts, edges, R8)
    assert face_graph_components(grid) == 1
    rev = voxelize(pts[::-1], edges, R8)  # same curve, reversed
    assert as_dict(grid).keys() == as_dict(rev).keys()
    assert flag_set(grid) == flag_set(rev)


# ---------------------------------------------------------------- hand cases on 8^3


def test_line_in_grid_planes():
    grid = voxelize(np.array([[-0.9, 0, 0], [0.9, 0, 0]]), [[0, 1]], R8)
    d = as_dict(grid)
    assert set(d) == {(i, 4, 4) for i in range(8)}  # on the plane: the higher cube
    assert flag_set(grid) == {((i, 4, 4), 0) for i in range(1, 8)}
    np.testing.assert_allclose(d[(0, 4, 4)][1], [0.4, -1, -1], atol=1e-6)
    np.testing.assert_allclose(d[(3, 4, 4)][1], [0, -1, -1], atol=1e-6)
    np.testing.assert_allclose(d[(7, 4, 4)][1], [-0.4, -1, -1], atol=1e-6)


@pytest.mark.parametrize("reverse", [False, True])
def test_line_through_cube_edges(reverse):
    pts = g2f([[0.5, 0.5, 4.5], [2.5, 2.5, 4.5]])
    if reverse:
        pts = pts[::-1]
    grid = voxelize(pts, [[0, 1]], R8)
    d = as_dict(grid)
    assert set(d) == {(0, 0, 4), (1, 0, 4), (1, 1, 4), (2, 1, 4), (2, 2, 4)}
    assert flag_set(grid) == {((1, 0, 4), 0), ((1, 1, 4), 1), ((2, 1, 4), 0), ((2, 2, 4), 1)}
    np.testing.assert_allclose(d[(1, 0, 4)][1], [-1, 1, 0], atol=1e-6)  # the contact edge
    np.testing.assert_allclose(d[(1, 1, 4)][1], [0, 0, 0], atol=1e-6)


def test_line_through_cube_corner():
    grid = voxelize(g2f([[0.5, 0.5, 0.5], [1.5, 1.5, 1.5]]), [[0, 1]], R8)
    assert set(as_dict(grid)) == {(0, 0, 0), (1, 0, 0), (1, 1, 0), (1, 1, 1)}
    assert flag_set(grid) == {((1, 0, 0), 0), ((1, 1, 0), 1), ((1, 1, 1), 2)}


def test_tiny_curve_in_one_cube():
    a, b = [2.2, 3.3, 4.4], [2.3, 3.35, 4.45]
    grid = voxelize(g2f([a, b]), [[0, 1]], R8)
    assert len(grid) == 1 and tuple(grid.cubes[0]) == (2, 3, 4)
    assert not grid.faces.any()
    mid = (np.array(a) + b) / 2
    np.testing.assert_allclose(grid.points[0], (mid - [2, 3, 4] - 0.5) * 2, atol=1e-5)


def test_junction_two_curves_in_one_cube():
    curves = [Line(g2f([1.5, 3.5, 3.5]), g2f([3.5, 3.5, 3.5])),
              Line(g2f([3.5, 3.5, 3.5]), g2f([3.5, 5.5, 3.5]))]
    poly = gt_polyline(curves, step=0.1)
    assert len(poly.points) == sum(len(c.sample(0.1)) for c in curves) - 1  # shared vertex
    grid = voxelize(poly.points, poly.edges, R8)
    d = as_dict(grid)
    assert set(d) == {(1, 3, 3), (2, 3, 3), (3, 3, 3), (3, 4, 3), (3, 5, 3)}
    assert flag_set(grid) == {((2, 3, 3), 0), ((3, 3, 3), 0), ((3, 4, 3), 1), ((3, 5, 3), 1)}
    # pieces in edge order, each half a cube long: half the arc length is the junction
    np.testing.assert_allclose(d[(3, 3, 3)][1], [0, 0, 0], atol=1e-5)
    assert face_graph_components(grid) == 1


def test_points_clipped_to_grid():
    grid = voxelize(np.array([[-1.5, 0.1, 0.1], [-0.8, 0.1, 0.1]]), [[0, 1]], R8)
    d = as_dict(grid)
    assert set(d) == {(0, 4, 4)}
    np.testing.assert_allclose(d[(0, 4, 4)][1], [-0.2, -0.2, -0.2], atol=1e-5)
    grid = voxelize(np.array([[1.0, 1.0, 1.0], [0.9, 0.95, 1.0]]), [[0, 1]], R8)
    assert set(as_dict(grid)) == {(7, 7, 7)}


def test_vertex_on_plane():
    # crossing at a polyline vertex on the plane x = 2
    grid = voxelize(g2f([[1.5, 1.5, 1.5], [2, 1.5, 1.5], [2.5, 1.5, 1.5]]),
                    [[0, 1], [1, 2]], R8)
    assert set(as_dict(grid)) == {(1, 1, 1), (2, 1, 1)}
    assert flag_set(grid) == {((2, 1, 1), 0)}
    # touching the plane at a vertex from below: the higher cube is not entered
    grid = voxelize(g2f([[1.5, 1.5, 1.5], [2, 2.5, 1.5], [1.5, 3.5, 1.5]]),
                    [[0, 1], [1, 2]], R8)
    assert set(as_dict(grid)) == {(1, 1, 1), (1, 2, 1), (1, 3, 1)}


def test_zero_length_curve_left_out():
    poly = gt_polyline([Line([0.1, 0.1, 0.1], [0.1, 0.1, 0.1]),
                        Line([0.1, 0.1, 0.1], [0.3, 0.1, 0.1])], step=0.05)
    assert len(poly.edges) == 4 and len(poly.points) == 5


def test_closed_curve_has_no_duplicate_point():
    c = Circle([0, 0, 0], [0, 0, 1], [1, 0, 0], 0.5)
    poly = gt_polyline([c], step=0.05)
    assert len(poly.edges) == len(poly.points)
    d = np.linalg.norm(poly.points[poly.edges[:, 0]] - poly.points[poly.edges[:, 1]], axis=1)
    assert d.max() <= 0.05 + 1e-12 and d.min() > 0.01
    assert np.all(np.bincount(poly.edges.ravel()) == 2)


def test_build_labels_maps_with_frame():
    curves = [Line([10, 20, 30], [30, 20, 30]), Line([30, 20, 30], [30, 25, 30])]
    frame = Frame.from_bounds([10, 20, 30], [30, 25, 31])
    out = build_labels(curves, frame, (16, 32))
    a = out.arrays
    assert set(a) >= {"gt_points", "gt_edges", "r16_cubes", "r16_faces", "r16_points",
                      "r32_cubes", "r32_faces", "r32_points"}
    np.testing.assert_allclose(frame.from_frame(a["gt_points"]).min(axis=0), [10, 20, 30],
                               atol=1e-4)
    assert np.abs(a["gt_points"]).max() <= 0.9 + 1e-6
    for r in (16, 32):
        assert face_graph_components(out.grids[r]) == 1


def test_speed_100k_segments():
    rng = np.random.default_rng(0)
    p = np.cumsum(rng.normal(0, 0.003, (100001, 3)), axis=0)
    p = p / np.abs(p).max() * 0.9
    e = np.stack([np.arange(100000), np.arange(1, 100001)], axis=1)
    t = time.perf_counter()
    grid = voxelize(p, e, 128)
    dt = time.perf_counter() - t
    assert len(grid) > 1000
    assert dt < 5.0, f"{dt:.2f} s for 100k segments at r=128"


def test_points_do_not_depend_on_edge_orientation():
    rng = np.random.default_rng(11)
    r = 16
    curves = [random_curves(rng, "spline")[0], random_curves(rng, "line")[0],
              Circle([0.1, 0, 0], [0.3, 0.2, 1], [1, 0, 0], 0.45)]
    poly = gt_polyline(curves, step=0.3 * 2 / r)
    base = voxelize(poly.points, poly.edges, r)
    flip = rng.random(len(poly.edges)) < 0.5
    edges = np.where(flip[:, None], poly.edges[:, ::-1], poly.edges)
    other = voxelize(poly.points, edges, r)
    np.testing.assert_array_equal(base.cubes, other.cubes)
    np.testing.assert_array_equal(base.faces, other.faces)
    np.testing.assert_allclose(base.points, other.points, atol=1e-5)


def test_closed_curve_seam_cube_gets_the_midpoint():
    # the same circle sampled from two start angles: the seam lies in different cubes,
    # and every cube point agrees (up to the chord error of the sampling)
    r = 16
    pts = []
    for t0 in (0.3, 0.3 + np.pi):
        c = Circle([0.02, -0.03, 0.01], [0.2, 0.1, 1], [1, 0, 0], 0.6, t0, t0 + 2 * np.pi)
        poly = gt_polyline([c], step=0.02 * 2 / r)
        assert np.all(np.bincount(poly.edges.ravel()) == 2)
        pts.append(voxelize(poly.points, poly.edges, r))
    a, b = pts
    np.testing.assert_array_equal(a.cubes, b.cubes)
    np.testing.assert_allclose(a.points, b.points, atol=0.02)
