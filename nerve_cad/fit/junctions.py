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
from ..grid import cube_size

__all__ = ["place_junctions"]

#: place_junctions: the on-line test's distance grows to this many times the tangent line
#: fits' RMS residual (noisy predicted points are off their lines anyway).
ON_LINE_NOISE_FACTOR = 3.0


def _line_fit(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt[0]


def _meeting_point(
    p0: np.ndarray, lines: list, max_shift: float, on_line: float = np.inf
) -> np.ndarray:
    """Least-squares point nearest to lines [(point, unit direction)], pulled lightly to p0;
    p0 itself when that is farther than ``max_shift`` or when p0 is farther than
    ``on_line`` from every line (a rounded corner: the cube point lies on the fillet)."""
    if len(lines) >= 2 and np.isfinite(on_line):
        off = [np.linalg.norm((p0 - c) - ((p0 - c) @ d) * d) for c, d in lines]
        if min(off) > on_line:
            return p0.copy()
    lam = 1e-3
    A = lam * np.eye(3)
    rhs = lam * p0
    for c, d in lines:
        P = np.eye(3) - np.outer(d, d)
        A += P
        rhs += P @ c
    x = np.linalg.solve(A, rhs)
    return x if np.linalg.norm(x - p0) <= max_shift else p0.copy()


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
    lines: dict[int, list] = {}
    noise: dict[int, float] = {}  # largest RMS residual of a junction's tangent line fits
    for seg in segments:
        if seg.closed:
            continue
        vs = seg.vertices
        for end, seq in ((vs[0], vs[1:]), (vs[-1], vs[-2::-1])):
            if int(end) not in jset:
                continue
            seq = seq[seq != end][:tangent_vertices]
            if len(seq) == 0:
                continue
            pts = v[seq]
            if len(pts) >= 2:
                c, d = _line_fit(pts)
                lines.setdefault(int(end), []).append((c, d))
                rel = pts - c
                res = float(np.sqrt(np.mean(np.sum((rel - np.outer(rel @ d, d)) ** 2, axis=1))))
                noise[int(end)] = max(noise.get(int(end), 0.0), res)
            else:
                d = pts[0] - v[end]
                n = np.linalg.norm(d)
                if n > 0:
                    lines.setdefault(int(end), []).append((pts[0], d / n))
    l = cube_size(resolution)
    shift = max_shift_cubes * l
    on_line = on_line_cubes * l
    corners = {int(c) for c in corner_ids}

    def test(j):
        if j not in corners:
            return np.inf
        local = noise.get(j, 0.0)
        if point_noise is not None:
            local = min(local, point_noise)
        return max(on_line, ON_LINE_NOISE_FACTOR * local)

    return {j: _meeting_point(v[j], lines.get(j, []), shift, test(j)) for j in sorted(jset)}

