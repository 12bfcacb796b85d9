"""grid_to_graph and graph traversal on small hand-made grids and graphs."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nerve_cad.graph.pwl import (
    adjacency,
    connected_components,
    drop_isolated,
    grid_to_graph,
    trace_paths,
)
from nerve_cad.values.grid import NerveGrid, PWLGraph


def _naive_edges(grid: NerveGrid) -> set:
    index = {tuple(c): m for m, c in enumerate(grid.cubes.tolist())}
    out = set()
    for m, c in enumerate(grid.cubes.tolist()):
        for a in range(3):
            if grid.faces[m, a]:
                nb = list(c)
                nb[a] -= 1
                if tuple(nb) in index:
                    out.add(tuple(sorted((m, index[tuple(nb)]))))
    return out


def test_grid_to_graph_line_and_dangling_flags():
    cubes = np.array([[1, 1, 1], [2, 1, 1], [3, 1, 1], [3, 2, 1], [0, 5, 5]])
    faces = np.zeros((5, 3), bool)
    faces[1, 0] = faces[2, 0] = faces[3, 1] = True
    faces[0, 0] = True  # neighbour (0,1,1) is empty
    faces[4, 0] = True  # would leave the grid
    points = np.random.default_rng(0).uniform(-1, 1, (5, 3))
    grid = NerveGrid(8, cubes, faces, points)
    g = grid_to_graph(grid)
    assert g.edges.tolist() == [[0, 1], [1, 2], [2, 3]]
    np.testing.assert_allclose(g.vertices, grid.global_points())


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 120))
def test_grid_to_graph_matches_naive(seed, m):
    rng = np.random.default_rng(seed)
    r = 8
    lin = rng.choice(r**3, size=min(m, r**3), replace=False)
    cubes = np.stack(np.unravel_index(lin, (r, r, r)), axis=1)
    faces = rng.random((len(lin), 3)) < 0.5
    grid = NerveGrid(r, cubes, faces, rng.uniform(-1, 1, (len(lin), 3)))
    g = grid_to_graph(grid)
    assert set(map(tuple, g.edges.tolist())) == _naive_edges(grid)


def _graph(n, edges):
    return PWLGraph(np.random.default_rng(1).random((n, 3)), edges)


def test_trace_paths_y_loop_and_hanging_loop():
    # Y: 0-1-2-3, 1-4-5 ; triangle loop 6-7-8 ; junction 9 with a loop 9-10-11-9 and 9-12
    edges = [
        (0, 1),
        (1, 2),
        (2, 3),
        (1, 4),
        (4, 5),
        (6, 7),
        (7, 8),
        (8, 6),
        (9, 10),
        (10, 11),
        (11, 9),
        (9, 12),
    ]
    g = _graph(13, edges)
    paths = trace_paths(g)
    got = sorted((tuple(p.vertices.tolist()), p.closed) for p in paths)
    assert ((0, 1), False) in got
    assert ((1, 2, 3), False) in got
    assert ((1, 4, 5), False) in got
    assert ((9, 12), False) in got
    loops = [p for p in paths if p.closed]
    assert len(loops) == 1 and sorted(loops[0].vertices.tolist()) == [6, 7, 8]
    hanging = [p for p in paths if not p.closed and p.vertices[0] == p.vertices[-1]]
    assert len(hanging) == 1 and sorted(hanging[0].vertices[1:-1].tolist()) == [10, 11]
    # every edge exactly once
    all_edges = np.concatenate([p.edges for p in paths])
    assert sorted(all_edges.tolist()) == list(range(len(g.edges)))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 40), st.floats(0.02, 0.3))
def test_trace_paths_partition_edges(seed, n, p):
    rng = np.random.default_rng(seed)
    a, b = np.triu_indices(n, 1)
    keep = rng.random(len(a)) < p
    g = PWLGraph(rng.random((n, 3)), np.stack([a[keep], b[keep]], 1))
    deg = g.degrees()
    paths = trace_paths(g)
    used = np.concatenate([p.edges for p in paths]) if paths else np.zeros(0, int)
    assert sorted(used.tolist()) == list(range(len(g.edges)))
    for path in paths:
        inner = path.vertices if path.closed else path.vertices[1:-1]
        assert np.all(deg[inner] == 2)
        if not path.closed:
            assert deg[path.vertices[0]] != 2 and deg[path.vertices[-1]] != 2
            # consecutive vertices joined by the listed edges
            pairs = np.sort(np.stack([path.vertices[:-1], path.vertices[1:]], 1), 1)
            assert np.array_equal(pairs, g.edges[path.edges])


def test_adjacency_components_drop_isolated():
    g = _graph(6, [(0, 1), (1, 2), (4, 5)])
    adj = adjacency(g)
    assert sorted(adj.neighbours(1).tolist()) == [0, 2]
    n, labels = connected_components(g)
    assert n == 3 and labels[0] == labels[2] and labels[4] == labels[5] != labels[0]
    d = drop_isolated(g)
    assert d.vertices.shape == (5, 3)
    np.testing.assert_array_equal(d.vertices[3], g.vertices[4])
    assert d.edges.tolist() == [[0, 1], [1, 2], [3, 4]]
