"""Where curves meet: the positions of junctions and corners (beyond the paper).

Junctions (vertices of degree >= 3) move to the least-squares meeting point of the incident
paths' end tangent lines (each a line fitted to the ``tangent_vertices`` path vertices next
to the junction), kept at the cube point if that moves more than ``max_shift_cubes * l``.
Corners (sharp turns inside a path) move the same way unless their cube point is off every
incident tangent line (farther than ``on_line_cubes * l`` or 3x the line fits' RMS
residual): then the turn is a fillet under a few cubes, the cube point lies on it, and
moving it to where the lines meet would cut the fillet's corner off by about 0.4 of its
radius.
"""

from __future__ import annotations

import numpy as np

from ..constants import (
    JUNCTION_MAX_SHIFT_CUBES,
    JUNCTION_ON_LINE_CUBES,
    JUNCTION_TANGENT_VERTICES,
)
from ..values.grid import cube_size
from .arcs import _Rows

__all__ = ["place_junctions"]

#: place_junctions: the on-line test's distance grows to this many times the tangent line
#: fits' RMS residual (noisy predicted points are off their lines anyway).
ON_LINE_NOISE_FACTOR = 3.0


def _line_fits(v: np.ndarray, seqs: list[np.ndarray]) -> tuple[np.ndarray, ...]:
    """Least-squares lines through the point groups ``v[seq]`` (each of >= 2 vertices), all
    at once: (centroids (G, 3), unit directions (G, 3), RMS residuals (G,)); the direction
    is the covariance's main eigenvector (``arcs._Rows.planes``: one batched ``eigh``)."""
    rows = _Rows([v[q] for q in seqs])
    c, rel, vec = rows.planes()
    d = vec[:, :, -1]
    sq = np.einsum("ij,ij->i", rel, rel) - np.einsum("ij,ij->i", rel, d[rows.row]) ** 2
    return c, d, np.sqrt(np.maximum(rows.sums(sq), 0.0) / rows.counts)


def _meeting_points(
    p0: np.ndarray, owner: np.ndarray, c: np.ndarray, d: np.ndarray, max_shift: float,
    on_line: np.ndarray,
) -> np.ndarray:
    """For each point ``p0[j]`` (J, 3), the least-squares point nearest to its lines
    (``c[i]``, unit ``d[i]`` for ``owner[i] == j``), pulled lightly to p0; p0 itself when
    that is farther than ``max_shift`` or when p0 is farther than ``on_line[j]`` from every
    one of its lines (at least two; a rounded corner: the cube point lies on the fillet)."""
    lam = 1e-3
    n_j = len(p0)
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # (L, 3, 3)
    A = np.zeros((n_j, 3, 3))
    np.add.at(A, owner, proj)
    A += lam * np.eye(3)
    rhs = np.zeros((n_j, 3))
    np.add.at(rhs, owner, np.einsum("lij,lj->li", proj, c))
    rhs += lam * p0
    x = np.linalg.solve(A, rhs[:, :, None])[:, :, 0] if n_j else np.zeros((0, 3))
    keep = np.linalg.norm(x - p0, axis=1) > max_shift
    counts = np.bincount(owner, minlength=n_j)
    rel = p0[owner] - c
    off = np.linalg.norm(rel - np.einsum("ij,ij->i", rel, d)[:, None] * d, axis=1)
    nearest = np.full(n_j, np.inf)
    np.minimum.at(nearest, owner, off)
    keep |= (counts >= 2) & np.isfinite(on_line) & (nearest > on_line)
    x[keep] = p0[keep]
    return x


def place_junctions(
    vertices: np.ndarray,
    segments,
    junction_ids,
    *,
    resolution: int,
    tangent_vertices: int = JUNCTION_TANGENT_VERTICES,
    max_shift_cubes: float = JUNCTION_MAX_SHIFT_CUBES,
    on_line_cubes: float = JUNCTION_ON_LINE_CUBES,
    corner_ids=(),
    point_noise: float | None = None,
) -> dict[int, np.ndarray]:
    """Positions of junction vertices: vertex index -> (3,) point.

    Each open segment ending at a junction contributes a line fitted to its
    ``tangent_vertices`` vertices next to the junction (the junction's own cube point
    excluded); the junction goes to the point nearest to all these lines in the
    least-squares sense (lightly pulled towards the cube point, which also settles
    parallel lines), or stays at the cube point when that is more than
    ``max_shift_cubes * l`` away.

    Args:
        vertices: (V, 3) graph vertex positions.
        segments: iterable of ``Segment``.
        junction_ids: vertex indices that are junctions (degree >= 3, corners).
        resolution: grid resolution r (l = 2 / r).
        on_line_cubes: a vertex of ``corner_ids`` stays at its cube point when that is
            farther than ``max(on_line_cubes * l, 3 * s)`` from every incident tangent
            line (a rounded corner); s is the RMS residual of its tangent line fits, or
            the smaller of that and ``point_noise`` when given.
        corner_ids: the junctions that are corners inside a path (degree 2).
        point_noise: the graph's point scatter (``pwl_noise``, frame units) or None: on
            exact points the residual at a fillet is its curvature, not noise.
    """
    v = vertices
    jset = {int(j) for j in junction_ids}
    ends: list[int] = []  # one entry per tangent line: its junction ...
    seqs: list[np.ndarray] = []  # ... and the path vertices next to it
    for seg in segments:
        if seg.closed:
            continue
        vs = seg.vertices
        for end, seq in ((vs[0], vs[1:]), (vs[-1], vs[-2::-1])):
            if int(end) not in jset:
                continue
            seq = seq[seq != end][:tangent_vertices]
            if len(seq) >= 2 or (len(seq) == 1 and np.any(v[seq[0]] != v[end])):
                ends.append(int(end))
                seqs.append(seq)
    order = sorted(jset)
    row = {j: i for i, j in enumerate(order)}
    owner = np.array([row[j] for j in ends], dtype=np.int64)
    c, d = np.zeros((len(seqs), 3)), np.zeros((len(seqs), 3))
    res = np.zeros(len(seqs))  # RMS residual of each line fit (0 for one vertex)
    multi = np.array([len(q) >= 2 for q in seqs], dtype=bool)
    if multi.any():
        c[multi], d[multi], res[multi] = _line_fits(v, [seqs[i] for i in np.flatnonzero(multi)])
    for i in np.flatnonzero(~multi):
        q, e = int(seqs[i][0]), ends[i]
        c[i] = v[q]
        d[i] = (v[q] - v[e]) / np.linalg.norm(v[q] - v[e])
    noise = np.zeros(len(order))  # largest RMS residual of a junction's tangent line fits
    np.maximum.at(noise, owner, res)
    l = cube_size(resolution)
    corners = np.isin(np.array(order, dtype=np.int64), np.fromiter(corner_ids, np.int64))
    local = noise if point_noise is None else np.minimum(noise, point_noise)
    test = np.where(corners, np.maximum(on_line_cubes * l, ON_LINE_NOISE_FACTOR * local), np.inf)
    p0 = v[np.array(order, dtype=np.int64)].reshape(-1, 3)
    x = _meeting_points(p0, owner, c, d, max_shift_cubes * l, test)
    return {j: x[i] for i, j in enumerate(order)}
