"""fit_curves on sampled curves fed as PWL graphs: types, Hausdorff error, shared junctions."""

import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree

from nerve_cad.fit import (
    FitOptions,
    fit_circle,
    fit_closed_spline,
    fit_curves,
    fit_open_spline,
)
from nerve_cad.values.curves import BSpline, Circle, Ellipse, Line
from nerve_cad.values.grid import PWLGraph, cube_size

R = 64
L = cube_size(R)


def _pwl(curves, *, noise=L / 10, seed=0, closed=None):
    """Each curve sampled about every l (with noise), chained into one graph."""
    rng = np.random.default_rng(seed)
    pts, edges = [], []
    for c in curves:
        s = c.sample(L)
        is_closed = c.is_closed if closed is None else closed
        if is_closed:
            s = s[:-1]
        s = s + rng.normal(scale=noise, size=s.shape)
        base = len(pts)
        pts += list(s)
        k = len(s)
        edges += [(base + i, base + i + 1) for i in range(k - 1)]
        if is_closed:
            edges.append((base + k - 1, base))
    return PWLGraph(np.array(pts), np.array(edges))


def _hausdorff(a, b, step=L / 10):
    pa, pb = a.sample(step), b.sample(step)
    return max(cKDTree(pb).query(pa)[0].max(), cKDTree(pa).query(pb)[0].max())


def _one(cs):
    assert len(cs.curves) == 1, cs.counts()
    return cs.curves[0]


def test_line():
    truth = Line([-0.5, -0.2, 0.1], [0.4, 0.3, -0.2])
    c = _one(fit_curves(_pwl([truth]), resolution=R))
    assert isinstance(c, Line)
    assert _hausdorff(c, truth) < 0.5 * L


def test_arc():
    truth = Circle([0.1, 0, 0], [0.2, 0.3, 1.0], [1, 0, 0], 0.4, 0.3, 0.3 + np.pi / 2)
    c = _one(fit_curves(_pwl([truth]), resolution=R))
    assert isinstance(c, Circle) and not c.is_full
    assert abs(c.radius - 0.4) < 0.25 * L  # ends are noisy and held fixed
    assert _hausdorff(c, truth) < 0.5 * L


def test_closed_circle_radius_center_normal():
    normal = np.array([0.3, -0.5, 1.0])
    truth = Circle([0.1, -0.2, 0.05], normal, [1, 0, 0], 0.3)
    cs = fit_curves(_pwl([truth]), resolution=R)
    c = _one(cs)
    assert isinstance(c, Circle) and c.is_full
    assert abs(c.radius - 0.3) < 0.05 * L
    assert np.linalg.norm(c.center - truth.center) < 0.1 * L
    assert abs(abs(c.normal @ truth.normal) - 1) < 1e-3
    assert _hausdorff(c, truth) < 0.5 * L
    assert len(cs.junctions) == 0


def test_closed_ellipse_is_periodic_spline():
    truth = Ellipse([0, 0.1, 0], [0, 0, 1], [1, 1, 0], 0.5, 0.25)
    c = _one(fit_curves(_pwl([truth]), resolution=R))
    assert isinstance(c, BSpline) and c.periodic
    np.testing.assert_allclose(c.start, c.end, atol=1e-12)
    assert _hausdorff(c, truth) < 0.5 * L


def test_open_elliptic_arc_and_free_spline():
    # free-form curves bending no tighter than ~3 l (tighter bends read as corners)
    ell = Ellipse([0, 0, 0], [0, 0, 1], [1, 0, 0], 0.5, 0.3, 0.0, np.pi)
    k = np.array([0, 0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 1, 1.0])
    ctrl = np.array(
        [
            [-0.6, 0, 0],
            [-0.4, 0.4, 0.2],
            [-0.1, -0.3, 0.4],
            [0.1, 0.5, -0.2],
            [0.3, -0.4, 0],
            [0.5, 0.2, 0.3],
            [0.6, 0, -0.3],
        ]
    ) * [1.0, 0.25, 0.25]  # tightest bend: radius ~2.9 l
    spl = BSpline(k, ctrl, 3)
    for truth in (ell, spl):
        g = _pwl([truth])
        c = _one(fit_curves(g, resolution=R))
        assert isinstance(c, BSpline) and not c.periodic
        assert _hausdorff(c, truth) < 0.6 * L
        # ends fixed exactly at the path's end vertices
        assert np.array_equal(c.control_points[0], g.vertices[0])
        assert np.array_equal(c.control_points[-1], g.vertices[-1])
        np.testing.assert_allclose(c.start, g.vertices[0], atol=1e-12)
        np.testing.assert_allclose(c.end, g.vertices[-1], atol=1e-12)


def test_paper_mode_no_arcs():
    truth = Circle([0, 0, 0], [0, 0, 1], [1, 0, 0], 0.4, 0.0, 2.0)
    c = _one(fit_curves(_pwl([truth]), resolution=R, options=FitOptions(fit_arcs=False)))
    assert isinstance(c, BSpline)
    assert _hausdorff(c, truth) < 0.5 * L


def test_very_short_paths_are_lines():
    g = PWLGraph(np.array([[0, 0, 0], [L, 0.3 * L, 0], [2 * L, 0, 0.5 * L]]), [(0, 1), (1, 2)])
    c = _one(fit_curves(g, resolution=R))
    assert isinstance(c, Line)
    g2 = PWLGraph(np.array([[0, 0, 0], [L, 0.3 * L, 0]]), [(0, 1)])
    no_tiny = FitOptions(tiny_circles=False)
    assert isinstance(_one(fit_curves(g2, resolution=R, options=no_tiny)), Line)


def test_isolated_pair_is_a_small_circle_on_exact_points_only():
    """A hole under a cube across, voxelised: two joined cubes whose points are the midpoints
    of the two arcs the cube face cuts it into; the back end makes it that circle."""
    from nerve_cad.labels.build import build_labels
    from nerve_cad.pipeline.backend import grid_to_curves
    from nerve_cad.values.frame import Frame

    rad = 0.3 * L
    # a plate's outline (a square) with the small hole inside, > 1 l from it
    sq = [np.array(p, float) for p in ([0, 0, 0], [8 * L, 0, 0], [8 * L, 8 * L, 0], [0, 8 * L, 0])]
    hole = Circle(
        np.array([4.1 * L, 4.37 * L, 0.0]), np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), rad
    )
    curves = [Line(a, b) for a, b in zip(sq, sq[1:] + sq[:1], strict=True)] + [hole]
    frame = Frame(np.zeros(3), 1.0)
    grid = build_labels(curves, frame, (R,)).grids[R]
    be = grid_to_curves(grid, exact=True)
    assert be.graph.edges.shape[0] > 0
    small = [c for c in be.curves.curves if isinstance(c, Circle)]
    assert len(small) == 1, be.curves.counts()
    assert _hausdorff(small[0], hole) < 0.5 * L
    assert abs(abs(small[0].normal @ hole.normal) - 1) < 1e-6  # in the plate's plane
    assert be.curves.counts().get("Line") == 4
    # paper mode (no pair kept) and noisy points: no circle
    assert not any(
        isinstance(c, Circle)
        for c in fit_curves(be.refined, resolution=R, options=FitOptions(tiny_circles=False),
                            exact=True).curves
    )
    # the same grid not said to be exact (a prediction): the pair is noise, removed
    assert not any(isinstance(c, Circle) for c in grid_to_curves(grid).curves.curves)
    rng = np.random.default_rng(1)
    noisy = PWLGraph(
        be.refined.vertices + rng.normal(scale=0.3 * L, size=be.refined.vertices.shape),
        be.refined.edges,
    )
    assert not any(
        isinstance(c, Circle) and c.radius < L for c in fit_curves(noisy, resolution=R).curves
    )


def _star(directions, *, center_offset, length=0.3, noise=0.0, seed=0):
    """Straight PWL rays from a junction vertex near the origin (at center_offset)."""
    rng = np.random.default_rng(seed)
    pts = [np.asarray(center_offset, float)]
    edges = []
    for d in directions:
        d = np.asarray(d, float) / np.linalg.norm(d)
        n = int(length / L)
        ray = d[None] * (np.arange(1, n + 1) * L)[:, None]
        ray = ray + rng.normal(scale=noise, size=ray.shape)
        base = len(pts)
        pts += list(ray)
        edges.append((0, base))
        edges += [(base + i, base + i + 1) for i in range(n - 1)]
    return PWLGraph(np.array(pts), np.array(edges))


def _end_points(c):
    if isinstance(c, Line):
        return [c.start_point, c.end_point]
    if isinstance(c, BSpline):
        return [c.control_points[0], c.control_points[-1]]
    return [c.start, c.end]


def test_isolated_pair_of_coincident_points_is_no_curve():
    # found on real ABC model 00004984's GT grid at r = 32: two cube points at one place,
    # joined, with no other neighbour; its tiny circle had no diameter (NaN, then a crash)
    line = Line([-0.3, 0, 0], [0.3, 0, 0]).sample(L)
    p = np.array([0.2, 0.3, 0.1])
    pts = np.vstack([line, p, p])
    k = len(line)
    edges = [(i, i + 1) for i in range(k - 1)] + [(k, k + 1)]
    cs = fit_curves(PWLGraph(pts, edges), resolution=R, exact=True)
    assert cs.counts() == {"Line": 1}


@pytest.mark.parametrize(
    "dirs",
    [
        [(-1, 0, 0), (1, 0, 0), (0, 1, 0)],  # T-junction
        [(1, 0, 0), (0, 1, 0), (0, 0, 1)],  # box corner
    ],
)
def test_junction_shared_exactly_and_placed_at_meeting_point(dirs):
    g = _star(dirs, center_offset=[0.3 * L, 0.25 * L, -0.2 * L], noise=L / 10)
    cs = fit_curves(g, resolution=R)
    assert len(cs.curves) == 3 and all(isinstance(c, Line) for c in cs.curves)
    assert cs.junctions.shape == (1, 3)
    j = cs.junctions[0]
    assert np.linalg.norm(j) < 0.2 * L  # moved from the cube point to where the lines meet
    for c in cs.curves:
        ends = _end_points(c)
        assert any(np.array_equal(e, j) for e in ends)  # bitwise equal


def test_junction_with_arc_and_spline_shares_end():
    # a junction where a line, an arc and a spline-like wiggle meet
    arc = Circle([0, -0.3, 0], [0, 0, 1], [0, 1, 0], 0.3, 0.0, np.pi / 2)  # starts at origin
    line = Line([0, 0, 0], [0.4, 0, 0.0])
    k = np.array([0, 0, 0, 0, 0.5, 1, 1, 1, 1.0])
    wig = BSpline(
        k,
        np.array([[0, 0, 0], [0, 0.05, 0.2], [0.05, -0.05, 0.35], [0, 0.08, 0.5], [0, 0, 0.7]]),
        3,
    )
    g = _pwl([arc, line, wig], noise=0.0)
    # merge the three start vertices into one junction vertex
    starts = [0]
    n0 = len(arc.sample(L))
    n1 = n0 + len(line.sample(L))
    starts = [0, n0, n1]
    e = g.edges.copy()
    for s in starts[1:]:
        e[e == s] = 0
    g = PWLGraph(g.vertices, e)
    # the wiggle as one spline (by default it is cut into the lines and arcs it turns through)
    cs = fit_curves(g, resolution=R, options=FitOptions(split_smooth=False))
    assert cs.counts() == {"Arc": 1, "Line": 1, "BSpline": 1}
    j = cs.junctions[0]
    for c in cs.curves:
        if isinstance(c, Circle):
            assert min(np.linalg.norm(c.start - j), np.linalg.norm(c.end - j)) < 1e-12
        else:
            assert any(np.array_equal(p, j) for p in _end_points(c))


def test_fit_circle_through_points_and_spline_helpers():
    t = np.linspace(0, 1.5, 20)
    pts = np.stack([0.5 * np.cos(t), 0.5 * np.sin(t), np.zeros_like(t)], 1)
    cf = fit_circle(pts, through=pts[[0, -1]])
    assert abs(cf.radius - 0.5) < 1e-9 and cf.error < 1e-20
    with pytest.raises(ValueError):
        fit_open_spline(pts[:3])
    loop = np.stack([np.cos(t * 4), np.sin(t * 4), 0 * t], 1)[:-1]
    s = fit_closed_spline(loop)
    assert s.periodic and s.is_closed


def test_loop_hanging_off_junction_is_full_circle_through_it():
    circ = Circle([0, -0.3, 0], [0, 0, 1], [0, 1, 0], 0.3)  # passes through the origin
    line = Line([0, 0, 0], [0.4, 0, 0.0])
    g = _pwl([circ, line], noise=0.0)
    n0 = len(circ.sample(L)) - 1
    e = g.edges.copy()
    e[e == n0] = 0
    g = PWLGraph(g.vertices, e)
    assert g.degrees()[0] == 3
    cs = fit_curves(g, resolution=R)
    assert cs.counts() == {"Circle": 1, "Line": 1}
    c = next(c for c in cs.curves if isinstance(c, Circle))
    j = cs.junctions[0]
    assert np.linalg.norm(c.start - j) < 1e-12
    assert abs(c.radius - 0.3) < 0.1 * L


# ---- the back end end to end: nerve-cad curves on a ground-truth item ---------------------


def _box_item(tmp_path, resolutions=(32, 64)):
    import cadquery as cq

    from converters.step.read import sharp_curves
    from nerve_cad.labels.build import build_labels
    from nerve_cad.values.frame import Frame

    shape = cq.Workplane().box(40.0, 25.0, 10.0).val().wrapped
    curves = sharp_curves(shape)
    assert len(curves) == 12
    frame = Frame.from_bounds([-20, -12.5, -5], [20, 12.5, 5])
    lab = build_labels(curves, frame, resolutions)
    path = tmp_path / "box.npz"
    np.savez(path, frame_center=frame.center, frame_scale=np.float64(frame.scale), **lab.arrays)
    return path, frame


def test_curves_command_box_oracle(tmp_path, capsys):
    import json

    from converters.step.read import step_edges
    from nerve_cad.cli import main

    item, frame = _box_item(tmp_path)
    out = tmp_path / "edges.step"
    assert main(["curves", str(item), "-o", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["resolution"] == 32
    assert report["curves"] == {"Line": 12} and report["junctions"] == 8
    edges = step_edges(out)
    assert len(edges) == 12 and {e.kind for e in edges} == {"Line"}
    corners = np.array([[x, y, z] for x in (-20, 20) for y in (-12.5, 12.5) for z in (-5, 5)])
    ends = np.array([p for e in edges for p in (e.curve.start, e.curve.end)])
    d = np.linalg.norm(ends[:, None] - corners[None], axis=2).min(axis=1)
    assert d.max() < 0.5 * cube_size(32) * frame.scale  # corners placed within half a cube
    # and at 64
    assert main(["curves", str(item), "-o", str(out), "--resolution", "64"]) == 0
    assert "12 curves" in capsys.readouterr().out


def test_curves_command_bad_input(tmp_path, capsys):
    from nerve_cad.cli import main

    missing = tmp_path / "nope.npz"
    assert main(["curves", str(missing), "-o", str(tmp_path / "a.step")]) == 2
    err = capsys.readouterr().err
    assert "nope.npz" in err and "no such file" in err and len(err.strip().splitlines()) == 1
    text = tmp_path / "text.npz"
    text.write_text("not a zip")
    assert main(["curves", str(text), "-o", str(tmp_path / "a.step")]) == 2
    assert "not a readable .npz" in capsys.readouterr().err
    item, _ = _box_item(tmp_path, resolutions=(32,))
    assert main(["curves", str(item), "-o", str(tmp_path / "a.step"), "--resolution", "64"]) == 2
    assert "no grid at resolution 64; it has 32" in capsys.readouterr().err
    assert not (tmp_path / "a.step").exists()


# ---- corners: G0 meetings of two curves at degree-2 vertices ---------------------------


def test_junction_on_a_networks_grid_moves_less_than_on_exact_points():
    # at r = 32 the cube point about a cube from where the three lines meet: exact GT
    # points move it there (up to 1.5 cubes), a network's points (whose tangent lines are
    # less sure) keep it (up to 0.75 cubes of 32^3, the frame distance of 1.5 of 64^3)
    g = _star([(-1, 0, 0), (1, 0, 0), (0, 1, 0)], center_offset=[1.2 * L, 1.2 * L, 1.0 * L])
    exact = fit_curves(g, resolution=32, exact=True).junctions
    predicted = fit_curves(g, resolution=32).junctions
    assert np.linalg.norm(exact[0]) < 0.2 * L
    assert np.array_equal(predicted[0], g.vertices[0])


def test_open_spline_stays_within_a_cube_of_its_polyline():
    # a short noisy path with one long gap (as network grids give them): interpolating its
    # 7 points swung 3.3 l off the polyline; the fit now takes fewer knots
    rng = np.random.default_rng(7)
    lc = 2 / 32
    t = np.cumsum(np.r_[0, rng.choice([1.0, 1.0, 1.0, 3.0], 6)]) * lc
    pts = np.stack([t, 0.02 * np.sin(8 * t), np.zeros(7)], 1) + rng.normal(0, 0.3 * lc, (7, 3))
    s = fit_open_spline(pts, tolerance=lc)
    samples = s.sample(lc / 20)
    seg = np.concatenate([np.linspace(a, b, 200) for a, b in zip(pts[:-1], pts[1:], strict=True)])
    assert np.linalg.norm(samples[:, None] - seg[None], axis=2).min(axis=1).max() < lc
    assert np.array_equal(s.control_points[0], pts[0])
    assert np.array_equal(s.control_points[-1], pts[-1])
    loose = fit_open_spline(pts).sample(lc / 20)  # held only to the longest gap (3 l)
    assert np.linalg.norm(loose[:, None] - seg[None], axis=2).min(axis=1).max() > 2 * lc


def test_open_corner_splits_into_two_lines_sharing_the_corner():
    a = Line([-0.3, 0, 0], [0, 0, 0])
    b = Line([0, 0, 0], [0, 0.25, 0.1])
    g = _pwl([a, b], noise=L / 10)
    # join the two polylines into one path through one corner vertex
    n0 = len(a.sample(L))
    e = g.edges.copy()
    e[e == n0] = n0 - 1
    g = PWLGraph(g.vertices, e)
    assert (g.degrees() == 1).sum() == 2
    cs = fit_curves(g, resolution=R)
    assert cs.counts() == {"Line": 2} and cs.junctions.shape == (1, 3)
    j = cs.junctions[0]
    assert np.linalg.norm(j) < 0.3 * L
    assert all(any(np.array_equal(p, j) for p in _end_points(c)) for c in cs.curves)
    # without corner splitting: one curve through the corner
    assert len(fit_curves(g, resolution=R, options=FitOptions(split_corners=False))) == 1


def test_closed_square_loop_is_four_lines():
    c = np.array([[0, 0, 0], [0.4, 0, 0], [0.4, 0.3, 0], [0, 0.3, 0]]) - 0.2
    sides = [Line(c[i], c[(i + 1) % 4]) for i in range(4)]
    pts = np.vstack([s.sample(L)[:-1] for s in sides])
    pts = pts + np.random.default_rng(3).normal(scale=L / 10, size=pts.shape)
    k = len(pts)
    g = PWLGraph(pts, [(i, (i + 1) % k) for i in range(k)])
    cs = fit_curves(g, resolution=R)
    assert cs.counts() == {"Line": 4} and len(cs.junctions) == 4
    d = np.linalg.norm(cs.junctions[:, None] - c[None], axis=2).min(axis=1)
    assert d.max() < 0.3 * L
    for line in cs.curves:
        for p in _end_points(line):
            assert any(np.array_equal(p, j) for j in cs.junctions)


def test_small_circles_and_arcs_are_not_split():
    circ = Circle([0, 0, 0], [0, 0, 1], [1, 0, 0], 3 * L)
    assert cs_counts(fit_curves(_pwl([circ], noise=L / 20), resolution=R)) == {"Circle": 1}
    arc = Circle([0, 0, 0], [0, 1, 1], [1, 0, 0], 3 * L, 0.0, np.pi)
    assert cs_counts(fit_curves(_pwl([arc], noise=L / 20), resolution=R)) == {"Arc": 1}


def cs_counts(cs):
    return cs.counts()


# ---- property test: noisy random graphs ---------------------------------------------------


def _random_graph(seed: int, n_curves: int, n_extra: int) -> PWLGraph:
    rng = np.random.default_rng(seed)
    pts, edges = [], []
    for _ in range(n_curves):
        k = int(rng.integers(2, 40))
        d = rng.normal(size=3)
        turn = rng.normal(scale=0.3, size=3)
        steps = [d / np.linalg.norm(d) * L]
        for _ in range(k - 1):
            nd = steps[-1] + turn * L * rng.random() + rng.normal(scale=0.3 * L, size=3)
            steps.append(nd / np.linalg.norm(nd) * L)
        walk = rng.uniform(-0.3, 0.3, 3) + np.cumsum(steps, axis=0)
        base = len(pts)
        pts += list(walk)
        edges += [(base + i, base + i + 1) for i in range(k - 1)]
        if rng.random() < 0.3 and k > 3:
            edges.append((base + k - 1, base))
    pts = np.array(pts).reshape(-1, 3)
    if n_extra and len(pts) > 1:
        pairs = cKDTree(pts).query_pairs(3 * L, output_type="ndarray")
        if len(pairs):
            pick = rng.choice(len(pairs), size=min(n_extra, len(pairs)), replace=False)
            edges += [tuple(p) for p in pairs[pick]]
    return PWLGraph(pts, np.array(edges, dtype=np.int64).reshape(-1, 2))


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


# derandomize: CI must not fail by chance; the one failing case found so far is pinned below.
@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(0, 2**31 - 1), st.integers(1, 6), st.integers(0, 10), st.booleans())
def test_fit_random_graphs(seed, n_curves, n_extra, refined):
    from nerve_cad.graph.refine import refine

    g = _random_graph(seed, n_curves, n_extra)
    if refined:
        g = refine(g, resolution=R)
    cs = fit_curves(g, resolution=R)
    if len(g.vertices) == 0:
        assert len(cs) == 0
        return
    lo, hi = g.vertices.min(0) - 4 * L, g.vertices.max(0) + 4 * L
    for c in cs.curves:
        s = c.sample(L)
        assert np.all(np.isfinite(s))
        assert np.all(s > lo) and np.all(s < hi)  # nothing flies off
    # every junction is the exact end of at least two curve ends
    for j in cs.junctions:
        n = 0
        for c in cs.curves:
            for p in _end_points(c):
                if isinstance(c, Circle):
                    n += np.linalg.norm(p - j) < 1e-9
                else:
                    n += np.array_equal(p, j)
        assert n >= 2


def test_g1_line_fillet_line_chain_is_split_into_lines_and_arc():
    a = Line([-0.3, 0, 0], [0, 0, 0])
    f = Circle([0, 0.1, 0], [0, 0, 1], [0, -1, 0], 0.1, 0.0, np.pi / 2)  # (0,0,0) -> (0.1,0.1,0)
    b = Line([0.1, 0.1, 0], [0.1, 0.4, 0])
    pts = np.vstack([a.sample(L)[:-1], f.sample(L)[:-1], b.sample(L)])
    pts = pts + np.random.default_rng(5).normal(scale=L / 20, size=pts.shape)
    g = PWLGraph(pts, [(i, i + 1) for i in range(len(pts) - 1)])
    cs = fit_curves(g, resolution=R)
    assert cs.counts() == {"Line": 2, "Arc": 1}
    assert len(cs.junctions) == 2
    truth = [a, f, b]
    for c in cs.curves:
        assert min(_hausdorff(c, t) for t in truth) < 0.5 * L
    # without split_smooth (the paper's way): one spline
    off = FitOptions(split_smooth=False)
    assert cs_counts(fit_curves(g, resolution=R, options=off)) == {"BSpline": 1}


def test_a_long_straight_stretch_into_a_free_form_bend_is_a_line_and_a_spline():
    # a 25 l edge that runs on, tangentially, into a free-form bend out of its plane: no
    # line, arc or chain of them as a whole; its straight stretch is a line of its own
    line = Line([0, 0, 0], [0.8, 0, 0])
    ctrl = np.array([[0.8, 0, 0], [0.95, 0, 0], [1.1, 0.1, 0.05], [1.15, 0.3, -0.05],
                     [1.05, 0.45, 0.1], [0.9, 0.5, 0.15]])
    tail = BSpline(np.array([0, 0, 0, 0, 1 / 3, 2 / 3, 1, 1, 1, 1.0]), ctrl, 3)
    pts = np.vstack([line.sample(L)[:-1], tail.sample(L)])
    pts = pts + np.random.default_rng(4).normal(scale=L / 20, size=pts.shape)
    g = PWLGraph(pts, [(i, i + 1) for i in range(len(pts) - 1)])
    cs = fit_curves(g, resolution=R)
    assert cs.counts() == {"Line": 1, "BSpline": 1}
    truth = np.vstack([line.sample(L / 10), tail.sample(L / 10)])
    out = np.vstack([c.sample(L / 10) for c in cs.curves])
    assert cKDTree(truth).query(out)[0].max() < 0.5 * L  # every piece on the truth
    assert cKDTree(out).query(truth)[0].max() < 0.5 * L  # all of the truth covered
    ln = next(c for c in cs.curves if isinstance(c, Line))
    assert ln.length() > 0.9 * line.length()
    # the paper's way and without the straight stretches: one spline
    off = FitOptions(split_straight=False)
    assert cs_counts(fit_curves(g, resolution=R, options=off)) == {"BSpline": 1}


def test_straight_runs_of_many_paths_are_cut_as_each_alone():
    from nerve_cad.fit.chains import straight_runs

    rng = np.random.default_rng(8)
    bend = Circle([0.5, 0.3, 0], [0, 0, 1], [0, -1, 0], 0.3, 0.0, np.pi / 2).sample(L)
    paths = [np.vstack([Line([-0.5, 0, 0], [0.5, 0, 0]).sample(L)[:-1], bend]),
             bend, Line([0, 0, 0], [0.2, 0, 0]).sample(L)]
    paths = [p + rng.normal(scale=L / 20, size=p.shape) for p in paths]
    together = straight_runs(paths, resolution=R)
    assert together == [straight_runs([p], resolution=R)[0] for p in paths]
    assert len(together[0]) == 1  # the line's end, where the bend starts
    assert together[1] == [] and together[2] == []  # both shorter than a stretch


def test_chain_from_a_junction_starts_at_the_placed_junction():
    # a T junction whose third branch is line-fillet-line: the junction is placed first,
    # then that branch is cut with its end at the placed point, which its first line
    # shares bitwise with the other two lines
    a = Line([0, 0, 0], [0.3, 0, 0])
    f = Circle([0.3, 0.1, 0], [0, 0, 1], [0, -1, 0], 0.1, 0.0, np.pi / 2)
    b = Line([0.4, 0.1, 0], [0.4, 0.4, 0])
    rng = np.random.default_rng(7)
    chain = np.vstack([a.sample(L)[1:-1], f.sample(L)[:-1], b.sample(L)])
    left = Line([0, 0, 0], [-0.3, 0, 0]).sample(L)[1:]
    down = Line([0, 0, 0], [0, -0.3, 0]).sample(L)[1:]
    pts = np.vstack([[0.4 * L, 0.3 * L, 0.0], chain, left, down])
    pts[1:] += rng.normal(scale=L / 20, size=pts[1:].shape)
    edges, at = [], 1
    for n in (len(chain), len(left), len(down)):
        edges += [(0, at)] + [(at + i, at + i + 1) for i in range(n - 1)]
        at += n
    cs = fit_curves(PWLGraph(pts, edges), resolution=R)
    assert cs.counts() == {"Line": 4, "Arc": 1}
    j = cs.junctions[np.argmin(np.linalg.norm(cs.junctions, axis=1))]
    assert np.linalg.norm(j) < 0.25 * L  # moved from the cube point to where the lines meet
    at_j = [c for c in cs.curves if isinstance(c, Line)
            and any(np.array_equal(e, j) for e in _end_points(c))]
    assert len(at_j) == 3  # the chain's first line among them
    for c in cs.curves:
        assert min(_hausdorff(c, t) for t in [a, f, b, Line([0, 0, 0], [-0.3, 0, 0]),
                                              Line([0, 0, 0], [0, -0.3, 0])]) < 0.5 * L


def test_chains_of_many_paths_are_cut_as_each_alone():
    from nerve_cad.fit.chains import split_lines_arcs, split_many

    a = Line([-0.3, 0, 0], [0, 0, 0])
    f = Circle([0, 0.1, 0], [0, 0, 1], [0, -1, 0], 0.1, 0.0, np.pi / 2)
    b = Line([0.1, 0.1, 0], [0.1, 0.4, 0])
    chain = np.vstack([a.sample(L)[:-1], f.sample(L)[:-1], b.sample(L)])
    ell = Ellipse([0, 0, 0], [0, 0, 1], [1, 0, 0], 0.5, 0.3, 0.0, np.pi).sample(L)
    rng = np.random.default_rng(2)
    paths = [p + rng.normal(scale=L / 20, size=p.shape) for p in (chain, ell, chain[::-1])]
    together = split_many(paths, resolution=R)
    assert together == [split_lines_arcs(p, resolution=R) for p in paths]
    assert together[1] is None  # the half ellipse stays one curve
    assert len(together[0]) == 2 and len(together[2]) == 2


def _rounded_rectangle(w, h, radius, noise, seed=3):
    """A closed loop: a w x h rectangle in z = 0 with corner fillets of ``radius`` (h = 2
    radius: a slot), sampled every l, jittered by ``noise``; (graph, its lines and arcs)."""
    hw, hh = w / 2 - radius, h / 2 - radius
    corners = [(hw, hh), (-hw, hh), (-hw, -hh), (hw, -hh)]
    parts = []
    for k, (cx, cy) in enumerate(corners):
        t0 = k * np.pi / 2
        parts.append(Circle([cx, cy, 0], [0, 0, 1], [1, 0, 0], radius, t0, t0 + np.pi / 2))
        d = np.array([np.cos(t0 + np.pi / 2), np.sin(t0 + np.pi / 2), 0])
        a, b = np.array([cx, cy, 0]) + radius * d, np.array([*corners[(k + 1) % 4], 0]) + radius * d
        if np.linalg.norm(b - a) > 0:
            parts.append(Line(a, b))
    pts = np.vstack([p.sample(L)[:-1] for p in parts])
    pts = pts + np.random.default_rng(seed).normal(scale=noise, size=pts.shape)
    n = len(pts)
    return PWLGraph(pts, [(i, (i + 1) % n) for i in range(n)]), parts


@pytest.mark.parametrize("shape, counts", [
    ((1.6, 1.2, 0.25), {"Line": 4, "Arc": 4}),  # a pocket's rounded outline
    ((2.0, 0.6, 0.3), {"Line": 2, "Arc": 2}),  # a slot: two lines, two half circles
])
def test_rounded_loops_are_lines_and_arcs(shape, counts):
    g, truth = _rounded_rectangle(*shape, noise=L / 20)
    cs = fit_curves(g, resolution=R)
    assert cs.counts() == counts
    every = cKDTree(np.vstack([t.sample(L / 10) for t in truth]))
    for c in cs.curves:  # each piece on the outline, and lines where it is straight
        assert every.query(c.sample(L / 10))[0].max() < 0.5 * L
        if isinstance(c, Line):
            assert min(_hausdorff(c, t) for t in truth if isinstance(t, Line)) < 0.5 * L
    # every piece ends where the next starts
    assert len(cs.junctions) == len(cs.curves)
    off = FitOptions(split_smooth=False)
    assert cs_counts(fit_curves(g, resolution=R, options=off)) == {"BSpline": 1}


def test_predicted_points_get_the_looser_arc_tolerance():
    # an arc whose points wander 0.4 l off it: an arc on a network's grid, where the
    # exact-point tolerance (0.35 l) would make it a spline
    truth = Circle([0, 0, 0], [0, 0, 1], [1, 0, 0], 0.5, 0.0, 2.0)
    pts = truth.sample(L)
    t = np.linspace(0, 1, len(pts))
    pts = pts * (1 + 0.4 * L / 0.5 * np.sin(3 * np.pi * t))[:, None]
    pts[[0, -1]] = truth.sample(L)[[0, -1]]
    g = PWLGraph(pts, [(i, i + 1) for i in range(len(pts) - 1)])
    assert fit_curves(g, resolution=R).counts() == {"Arc": 1}
    exact = fit_curves(g, resolution=R, exact=True)
    assert exact.counts() != {"Arc": 1}


def test_split_smooth_keeps_each_circle_on_its_own_loop():
    # a circle loop traced before a G1 chain that split_smooth cuts: the cut shifts the
    # segment indices, and the circle must stay with its loop (it once went to the wrong
    # segment, and the loop behind it was lost)
    loop = Circle([0.5, 0.5, 0], [0, 0, 1], [1, 0, 0], 0.15, 0.0, 2 * np.pi)
    ring = loop.sample(L)[:-1]
    a = Line([-0.3, 0, 0], [0, 0, 0])
    f = Circle([0, 0.1, 0], [0, 0, 1], [0, -1, 0], 0.1, 0.0, np.pi / 2)
    b = Line([0.1, 0.1, 0], [0.1, 0.4, 0])
    chain = np.vstack([a.sample(L)[:-1], f.sample(L)[:-1], b.sample(L)])
    chain = chain + np.random.default_rng(5).normal(scale=L / 20, size=chain.shape)
    n = len(ring)
    edges = [(i, (i + 1) % n) for i in range(n)]
    edges += [(n + i, n + i + 1) for i in range(len(chain) - 1)]
    # the chain's vertices first, so that its segments come before the loop's
    g = PWLGraph(np.vstack([ring, chain]), edges)
    order = np.r_[np.arange(n, n + len(chain)), np.arange(n)]
    inv = np.argsort(order)
    g = PWLGraph(g.vertices[order], inv[np.asarray(edges)])
    cs = fit_curves(g, resolution=R, options=FitOptions(split_smooth=True))
    assert cs.counts() == {"Line": 2, "Arc": 1, "Circle": 1}
    full = [c for c in cs.curves if isinstance(c, Circle) and c.is_full]
    assert len(full) == 1 and _hausdorff(full[0], loop) < 0.2 * L


def _rounded_corner(radius):
    """One open path: a line along -x, a quarter fillet of ``radius``, a line along +y,
    sampled every l (exact points, as on a GT grid); returns (graph, dense true samples)."""
    a = Line([-0.3, 0, 0], [-radius, 0, 0])
    arc = Circle(
        np.array([-radius, radius, 0.0]),
        np.array([0, 0, 1.0]),
        np.array([0, -1.0, 0]),
        radius,
        0.0,
        np.pi / 2,
    )
    b = Line([0, radius, 0], [0, 0.3, 0])
    dense = np.concatenate([a.sample(L / 50), arc.sample(L / 50), b.sample(L / 50)])
    seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    idx = np.searchsorted(s, np.arange(0, s[-1], L))
    pts = np.vstack([dense[idx], dense[-1:]])
    edges = np.stack([np.arange(len(pts) - 1), np.arange(1, len(pts))], 1)
    return PWLGraph(pts, edges), dense


def _set_hausdorff(cs, dense):
    out = np.concatenate([c.sample(L / 10) for c in cs.curves])
    return max(cKDTree(dense).query(out)[0].max(), cKDTree(out).query(dense)[0].max())


def test_rounded_corner_keeps_its_cube_point_sharp_corner_still_moves():
    """A fillet under a few cubes reads as a corner; its cube point lies on the fillet, off
    both tangent lines, so it stays (HD ~ the sagitta) instead of moving to where the lines
    meet (HD ~ 0.4 radius). A sharp corner still goes to the meeting point."""
    g, dense = _rounded_corner(2.0 * L)
    cs = fit_curves(g, resolution=R)
    assert cs.junctions.shape[0] >= 1
    hd = _set_hausdorff(cs, dense)
    always_move = FitOptions(junction_on_line_cubes=np.inf)
    hd_moved = _set_hausdorff(fit_curves(g, resolution=R, options=always_move), dense)
    assert hd < 0.5 * L < hd_moved
    sharp, dense_sharp = _rounded_corner(1e-9)
    cs = fit_curves(sharp, resolution=R)
    assert cs.counts() == {"Line": 2}
    assert _set_hausdorff(cs, dense_sharp) < 0.1 * L


def test_circle_tolerance_tight_on_exact_points_loose_on_noisy_ones():
    """An ellipse 0.7 l off a circle is not a circle, from exact points (tight 0.4 l
    tolerance) or a network's (0.5 l); a true circle from points jittered by 0.15 l still
    is (the tolerance grows with the points' scatter, fit.pwl_noise)."""
    from nerve_cad.fit import pwl_noise

    rad = 20 * L
    ell = Ellipse(
        np.zeros(3),
        np.array([0, 0, 1.0]),
        np.array([1.0, 0, 0]),
        rad + 0.7 * L,
        rad - 0.7 * L,
        0.0,
        2 * np.pi,
    )
    g = _pwl([ell], noise=0.0, closed=True)
    assert pwl_noise(g) < 0.05 * L
    assert not isinstance(_one(fit_curves(g, resolution=R)), Circle)
    assert not isinstance(_one(fit_curves(g, resolution=R, exact=True)), Circle)
    fixed = FitOptions(adapt_to_noise=False, predicted_tolerance_cubes=0.0)
    loose = FitOptions(circle_max_deviation_cubes=1.0, adapt_to_noise=False)
    assert isinstance(_one(fit_curves(g, resolution=R, options=loose)), Circle)
    circ = Circle(np.zeros(3), np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), rad)
    noisy = _pwl([circ], noise=0.15 * L, seed=3)
    assert pwl_noise(noisy) > 0.14 * L
    assert isinstance(_one(fit_curves(noisy, resolution=R)), Circle)
    assert not isinstance(_one(fit_curves(noisy, resolution=R, options=fixed)), Circle)


def test_a_networks_loop_may_stray_half_a_cube_from_its_circle():
    """A loop 0.45 l off a circle (a hole as the network places its cube points) is a
    circle on a network's grid (0.5 l, ``predicted_tolerance_cubes``), not on exact ground
    truth (0.4 l)."""
    rad = 12 * L
    ell = Ellipse(np.zeros(3), np.array([0, 0, 1.0]), np.array([1.0, 0, 0]),
                  rad + 0.45 * L, rad - 0.45 * L, 0.0, 2 * np.pi)
    g = _pwl([ell], noise=0.0, closed=True)
    assert isinstance(_one(fit_curves(g, resolution=R)), Circle)
    assert not isinstance(_one(fit_curves(g, resolution=R, exact=True)), Circle)


def test_fit_random_graph_found_by_hypothesis():
    # an open cubic bulged just past 4 l here while splines were held only to the longest
    # data gap; now to a cube from the polyline's segments
    g = _random_graph(2, 1, 4)
    cs = fit_curves(g, resolution=R)
    lo, hi = g.vertices.min(0) - 4 * L, g.vertices.max(0) + 4 * L
    for c in cs.curves:
        s = c.sample(L)
        assert np.all(s > lo) and np.all(s < hi)


def test_fit_elliptic_arc_exact_and_smooth_conic_path_not_split_at_its_tight_end():
    from nerve_cad.fit import fit_elliptic_arc

    ell = Ellipse(
        np.array([0.1, -0.2, 0.3]),
        np.array([1.0, 1, 0]) / np.sqrt(2),
        np.array([0, 0, 1.0]),
        3 * L,
        1.5 * L,
        -1.2,
        3.9,
    )
    pts = ell.evaluate(np.linspace(ell.t0, ell.t1, 15))
    fit = fit_elliptic_arc(pts)
    assert fit is not None
    assert np.allclose(fit.center, ell.center, atol=1e-9)
    assert np.isclose(fit.major_radius, ell.major_radius) and np.isclose(
        fit.minor_radius, ell.minor_radius
    )
    assert np.allclose(fit.evaluate([fit.t0, fit.t1]), pts[[0, -1]], atol=1e-12)
    assert fit_elliptic_arc(np.linspace([0, 0, 0], [1, 0, 0], 8)) is None  # a line
    # the path's tight end turns like a corner: split without the conic test, whole with it
    edge = Line(np.array([0.5, 0.5, 0.5]), np.array([0.5 + 10 * L, 0.5, 0.5]))
    g = _pwl([ell, edge], noise=0.0, closed=False)
    split = [
        c
        for c in fit_curves(g, resolution=R, options=FitOptions(smooth_conics=False),
                            exact=True).curves
        if not isinstance(c, Line)
    ]
    assert len(split) >= 2
    whole = [c for c in fit_curves(g, resolution=R, exact=True).curves
             if not isinstance(c, Line)]
    assert len(whole) == 1
    whole = whole[0]
    assert _hausdorff(whole, ell) < 0.2 * L
    pieces = np.vstack([c.sample(L / 10) for c in split])
    ref = ell.sample(L / 10)
    split_hd = max(cKDTree(pieces).query(ref)[0].max(), cKDTree(ref).query(pieces)[0].max())
    assert _hausdorff(whole, ell) < split_hd
    # points not said to be exact (a prediction): split as before
    noisy = _pwl([ell, edge], noise=0.15 * L, closed=False, seed=2)
    assert len(fit_curves(noisy, resolution=R).curves) == len(
        fit_curves(noisy, resolution=R, options=FitOptions(smooth_conics=False)).curves
    )


def test_loops_fitted_together_match_fit_circle_one_at_a_time():
    """``fit_loops`` (every closed loop's circle test at once) gives what ``fit_circle``
    gives each loop: noisy circles of several sizes and tilts, a square, an ellipse, a
    saddle that is off any plane (None under max_distance), a three-point loop."""
    from nerve_cad.fit.arcs import fit_loops
    from nerve_cad.fit.circles import fit_circle

    rng = np.random.default_rng(3)
    loops = []
    for radius, tilt in ((3 * L, 0.0), (10 * L, 0.7), (0.4, 1.2)):
        n = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
        c = Circle(rng.normal(scale=0.2, size=3), n, np.array([0.0, 1.0, 0.0]), radius, 0.0,
                   2 * np.pi)
        loops.append(c.sample(L)[:-1] + rng.normal(scale=L / 10, size=(len(c.sample(L)) - 1, 3)))
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    square = np.array([[np.clip(np.cos(a) * 1.5, -1, 1), np.clip(np.sin(a) * 1.5, -1, 1), 0]
                       for a in t]) * 8 * L
    ellipse = np.stack([12 * L * np.cos(t), 5 * L * np.sin(t), np.zeros_like(t)], axis=1)
    saddle = np.stack([6 * L * np.cos(t), 6 * L * np.sin(t), 3 * L * np.cos(2 * t)], axis=1)
    # a loop folded onto a line: its algebraic fit is singular, so fit_circle fits it alone
    folded = np.stack([4 * L * np.cos(t), np.zeros_like(t), np.zeros_like(t)], axis=1)
    loops += [square, ellipse, saddle, folded, np.array([[0.0, 0, 0], [L, 0, 0], [0, L, 0]])]
    for max_distance in (None, L):
        with warnings.catch_warnings():  # no rounding warnings from the rows fitted alone
            warnings.simplefilter("error", RuntimeWarning)
            together = fit_loops(loops, max_distance=max_distance)
        for pts, got in zip(loops, together, strict=True):
            want = fit_circle(pts, max_distance=max_distance)
            assert (got is None) == (want is None)
            if want is None:
                continue
            np.testing.assert_allclose(got.center, want.center, atol=1e-9)
            assert abs(abs(got.normal @ want.normal) - 1) < 1e-9
            assert got.radius == pytest.approx(want.radius, abs=1e-9)
            np.testing.assert_allclose(got.distances, want.distances, atol=1e-9)
    assert fit_loops(loops, max_distance=L)[-3] is None  # the saddle leaves every plane
    assert fit_loops([]) == []


def test_open_corners_of_many_paths_are_each_paths_corners():
    """``find_open_corners`` gives ``find_corners`` of each path: zig-zags, a straight
    path, paths too short to have corners, a path with repeated points."""
    from nerve_cad.fit import find_corners, find_open_corners

    rng = np.random.default_rng(5)
    paths = []
    for k in (3, 4, 5, 9, 17, 40):
        turns = rng.choice([0.0, 0.0, 0.0, 1.4], size=k)
        heading = np.cumsum(turns)
        steps = np.stack([np.cos(heading), np.sin(heading), rng.normal(0, 0.05, k)], axis=1)
        paths.append(np.cumsum(steps, axis=0) * L)
    paths.append(np.linspace([0, 0, 0], [10 * L, 0, 0], 11))
    paths.append(np.repeat(paths[3], 2, axis=0))
    got = find_open_corners(paths, angle_degrees=45.0)
    want = [find_corners(p, angle_degrees=45.0) for p in paths]
    assert any(len(w) for w in want)
    for g, w in zip(got, want, strict=True):
        assert np.array_equal(g, w)
